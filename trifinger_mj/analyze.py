"""python -m trifinger_mj.analyze DIR [DIR ...] [--baseline CONDITION] [--metric fractional_success] [--threshold 0.5]
    [--levels 0.5,0.8,0.9] [--window 20] [--count-source-steps] [--target-stage-only] [--out DIR]

Groups runs by condition (a sweep's `<condition>/seed=<k>` folders, or each run on its own), computes per
seed the jump start, time to threshold, asymptotic performance, area under the curve and transfer ratio
against the baseline condition, summarises them across seeds with 95 % t intervals (Welch's for differences),
and writes report.md with the table, learning curves (mean and confidence band, stage-switch markers),
per run the env steps and wall time to each of `--levels` (training curve and deterministic evaluations)
and, where `python -m trifinger_mj.evaluate` was run, bars of in- and out-of-distribution success.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from trifinger_mj import metrics
from trifinger_mj.lifetime import stop_with_launcher
from trifinger_mj.paths import FolderError, check_creatable

METRICS = ("fractional_success", "mean_fractional_success", "success", "return")
_SEED_DIR = re.compile(r"^seed=(\d+)$")


@dataclass
class Run:
    path: Path
    condition: str
    seed: int
    steps: np.ndarray
    values: np.ndarray
    stages: np.ndarray
    wall_times: np.ndarray  # seconds since the run started, at each episode's end
    summary: dict = field(default_factory=dict)
    evaluation: dict = field(default_factory=dict)
    eval_curve: list[tuple[float, float]] = field(default_factory=list)  # (env step, evaluated value) in training

    @property
    def source_steps(self) -> int:
        return int(self.summary.get("transfer", {}).get("source_env_steps", 0))

    @property
    def source_fingerprint(self) -> str | None:
        """Which source agent the run was fine-tuned from (transfer.actor_fingerprint); None if unrecorded."""
        return self.summary.get("transfer", {}).get("source_fingerprint")

    @property
    def switches(self) -> list[int]:
        return list(self.summary.get("stage_switches", []))

    @property
    def target_stage(self) -> int:
        """The index of the run's final curriculum stage, the target task (the highest stage reached where
        the summary does not say, as for a run that has not finished)."""
        return target_stage_of(self.summary, self.stages)


def find_runs(paths: list[Path], metric: str, target_stage_only: bool = False) -> list[Run]:
    """Every run (a folder with episodes.csv, or a study's exported curve.csv: curve_files) under `paths`."""
    runs = []
    for root in paths:
        if not root.exists():
            raise ValueError(f"{root} does not exist")
        for csv_path in curve_files(root):
            run_dir = csv_path.parent
            match = _SEED_DIR.match(run_dir.name)
            condition, seed = (run_dir.parent.name, int(match.group(1))) if match else (run_dir.name, 0)
            rows = read_curve(csv_path, metric)
            if not rows:
                continue
            steps = np.array([int(r["env_step"]) for r in rows], dtype=float)
            values = np.array([float(r[metric]) for r in rows])
            stages = np.array([int(r["stage"]) for r in rows])
            wall_times = np.array([float(r["wall_time"]) for r in rows])  # since the run started
            summary = _read_json(run_dir / "summary.json")
            start = 0.0
            if target_stage_only:  # drop earlier curriculum stages and count steps from the final stage's start
                on_target = stages == target_stage_of(summary, stages)
                if not on_target.any():
                    continue  # never reached the target task: nothing to analyse on it
                first = int(np.argmax(on_target))
                start = steps[first - 1] if first else 0.0  # where the previous stage's last episode ended
                steps, values, stages = steps[first:] - start, values[first:], stages[first:]
                wall_times = wall_times[first:]
            evaluation = _read_json(run_dir / "eval" / "results.json").get("splits", {})
            eval_curve = []
            if (run_dir / "evaluations.csv").exists():
                evaluations = read_rows(run_dir / "evaluations.csv", {"env_step": int, f"{metric}_mean": float})
                eval_curve = [(int(r["env_step"]) - start, float(r[f"{metric}_mean"]))
                              for r in evaluations if int(r["env_step"]) > start]
            runs.append(Run(run_dir, condition, seed, steps, values, stages, wall_times, summary, evaluation,
                            eval_curve))
    return runs


CURVE_FILE = "curve.csv"  # a run's binned learning curve, as `python -m trifinger_mj.study` exports it


def curve_files(root: Path) -> list[Path]:
    """Each run's per-episode log (episodes.csv) below `root`, or where a folder has none, its exported binned
    curve (curve.csv): analyze reads a study's results/ folder as it reads run folders."""
    logs = set(root.rglob("episodes.csv"))
    binned = {p for p in root.rglob(CURVE_FILE) if not (p.parent / "episodes.csv").exists()}
    return sorted(logs | binned)


def read_curve(path: Path, metric: str = "fractional_success") -> list[dict[str, str]]:
    """The rows of episodes.csv (checked: read_rows); a binned curve.csv (a row per bin: its last episode's env
    step, its number of `episodes`, their means) comes back as per-episode rows again, each bin's episodes at
    env steps spread evenly over the bin with the bin's means, so that windows of episodes (start, final,
    rolling means) mean what they do on the full log: exactly so for windows of whole bins."""
    columns = {"env_step": int, "stage": int, "wall_time": float, metric: float}
    if path.name == CURVE_FILE:
        columns["episodes"] = int
    rows = read_rows(path, columns)
    if path.name != CURVE_FILE:
        return rows
    episodes, previous = [], 0
    for row in rows:
        count, end = int(row["episodes"]), int(row["env_step"])
        for j in range(1, count + 1):
            episodes.append({**row, "env_step": str(previous + round(j * (end - previous) / count))})
        previous = end
    return episodes


def read_rows(path: Path, columns: dict[str, type]) -> list[dict[str, str]]:
    """The rows of a CSV log whose header names `columns` and whose rows hold an int or float (as `columns`
    says) in each; raises ValueError naming the file, the line and what was expected. A last row cut short,
    as a crash mid-write leaves it, is left out with a warning."""
    text = path.read_text(errors="replace")
    try:
        lines = list(csv.reader(io.StringIO(text)))
    except csv.Error as err:  # e.g. a NUL byte
        raise ValueError(f"{path} is not a CSV log ({err}); expected a header naming {', '.join(columns)}") from None
    if not lines:
        return []
    header, rows = lines[0], lines[1:]
    missing = [c for c in columns if c not in header]
    if missing:
        raise ValueError(f"{path}, line 1: the header lacks the column(s) {', '.join(missing)}; expected a header "
                         f"naming {', '.join(columns)} (it reads {','.join(header)[:120]!r})")
    if rows and (not text.endswith("\n") or len(rows[-1]) < len(header)):
        print(f"warning: {path}, line {len(lines)}: the last row is cut short (as a crash mid-write leaves it); "
              "left out", file=sys.stderr)
        rows = rows[:-1]
    for line, row in enumerate(rows, start=2):
        if len(row) != len(header):
            raise ValueError(f"{path}, line {line}: {len(row)} values where the header names {len(header)} columns")
        for name, kind in columns.items():
            value = row[header.index(name)]
            try:
                kind(value)
            except ValueError:
                expected = "an integer" if kind is int else "a number"
                raise ValueError(f"{path}, line {line}: {name} is {value!r}, expected {expected}") from None
    return [dict(zip(header, row)) for row in rows]


def target_stage_of(summary: dict, stages: np.ndarray) -> int:
    if "curriculum_stages" in summary:
        return len(summary["curriculum_stages"]) - 1
    return int(stages.max()) if len(stages) else 0


def _read_json(path: Path) -> dict:
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except ValueError as err:
        raise ValueError(f"{path} is not valid JSON ({err}); rewrite it (e.g. rerun the command that wrote it) "
                         "or move it away") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path} holds a {type(data).__name__}, expected a JSON object")
    return data


def per_seed_metrics(run: Run, window: int, threshold: float, count_source_steps: bool) -> dict[str, float | None]:
    """Start and time to threshold are taken on the target task: the final curriculum stage's episodes (all
    of a run without a curriculum), with steps counted from the run's start. Final and area: the whole run."""
    target = run.stages == run.target_stage  # empty for a run that never got there: no start, never reached
    ttt = metrics.time_to_threshold(run.steps[target], run.values[target], threshold, window)
    extra_steps = run.source_steps if count_source_steps else 0
    return {
        "start": metrics.jump_start(run.values[target], window) if target.any() else float("nan"),
        "final": metrics.asymptotic(run.values, window),
        "time_to_threshold": None if ttt is None else ttt + extra_steps,
        "length": float(run.steps[-1]) + extra_steps,  # what a run that never reached the threshold ran
        "area": metrics.area_under_curve(run.steps, run.values, window),
    }


def analyze(runs: list[Run], baseline: str | None, window: int, threshold: float,
            count_source_steps: bool) -> dict[str, dict]:
    """Per condition: per-seed metrics and their across-seed means with t intervals."""
    conditions: dict[str, list[Run]] = {}
    for run in runs:
        conditions.setdefault(run.condition, []).append(run)
    if baseline is not None and baseline not in conditions:
        raise ValueError(f"baseline condition {baseline!r} not found; conditions: {sorted(conditions)}")
    per_seed = {c: [per_seed_metrics(r, window, threshold, count_source_steps) for r in rs] for c, rs in conditions.items()}
    base = per_seed.get(baseline, [])
    results = {}
    for condition, seeds in per_seed.items():
        itself = condition == baseline
        reached = sum(m["time_to_threshold"] is not None for m in seeds)
        # A run that never reached the threshold counts with its length: the mean is then a lower bound.
        steps_to_threshold = [m["length"] if m["time_to_threshold"] is None else m["time_to_threshold"] for m in seeds]
        results[condition] = {
            "seeds": len(seeds),
            "start": metrics.mean_ci([m["start"] for m in seeds]),
            "final": metrics.mean_ci([m["final"] for m in seeds]),
            "area": metrics.mean_ci([m["area"] for m in seeds]),
            "jump_start": against(seeds, base, "start", itself=itself),
            "asymptotic_gain": against(seeds, base, "final", itself=itself),
            "transfer_ratio": against(seeds, base, "area", ratio=True, itself=itself),
            "time_to_threshold": metrics.mean_ci(steps_to_threshold) if reached else (np.nan, np.nan, np.nan),
            "reached": reached,
            "per_seed": seeds,
        }
    return results


def against(seeds: list[dict], base: list[dict], key: str, ratio: bool = False,
            itself: bool = False) -> tuple[float, float, float]:
    """A condition's mean minus (or over) the baseline's, with Welch's interval (the log ratio's for a ratio)."""
    if itself:  # the baseline against itself: exactly no difference, not two resamplings of one group
        return (1.0, 1.0, 1.0) if ratio else (0.0, 0.0, 0.0)
    return metrics.compare_ci([m[key] for m in seeds], [m[key] for m in base], ratio=ratio)


def learning_speed(run: Run, levels: list[float], window: int) -> dict[float, dict[str, float | None]]:
    """Per level: env steps and wall time until the rolling training curve, and until a deterministic
    evaluation during training, first reached it (None where it never did). The training curve counts as
    in time_to_threshold: full windows of the final stage's episodes."""
    target = np.nonzero(run.stages == run.target_stage)[0]
    speed = {}
    for level in levels:
        row: dict[str, float | None] = {"train_steps": None, "train_minutes": None,
                                        "eval_steps": None, "eval_minutes": None}
        reached = metrics.first_reaching(run.values[target], level, window)
        if reached is not None:
            episode = target[reached]
            row["train_steps"], row["train_minutes"] = float(run.steps[episode]), run.wall_times[episode] / 60
        evaluated = [step for step, value in run.eval_curve if value >= level]
        if evaluated:  # evaluations run at an episode's end, whose wall time episodes.csv has
            index = min(int(np.searchsorted(run.steps, evaluated[0])), len(run.steps) - 1)
            row["eval_steps"], row["eval_minutes"] = float(evaluated[0]), run.wall_times[index] / 60
        speed[level] = row
    return speed


def _ci(value: tuple[float, float, float], digits: int = 3) -> str:
    mean, low, high = value
    if np.isnan(mean):
        return "n/a"
    if np.isnan(low):
        return f"{mean:.{digits}f} [n/a]"
    return f"{mean:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def plot_curves(runs: list[Run], window: int, metric: str, path: Path, points: int = 200,
                colors: dict[str, str] | None = None) -> None:
    """Mean curve and 95 % band per condition; `colors` fixes a condition's colour across figures."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    conditions: dict[str, list[Run]] = {}
    for run in runs:
        conditions.setdefault(run.condition, []).append(run)
    for index, (condition, group) in enumerate(sorted(conditions.items())):
        color = (colors or {}).get(condition, f"C{index % 10}")
        grid = np.linspace(max(r.steps[0] for r in group), min(r.steps[-1] for r in group), points)
        curves = np.array([metrics.on_grid(r.steps, r.values, grid, window) for r in group])
        mean = np.nanmean(curves, axis=0)
        bands = np.array([metrics.mean_ci(curves[:, i])[1:] for i in range(points)])
        ax.plot(grid, mean, color=color, label=f"{condition} (n={len(group)})")
        ax.fill_between(grid, bands[:, 0], bands[:, 1], color=color, alpha=0.2, linewidth=0)
        for switch in sorted({s for r in group for s in r.switches}):
            ax.axvline(switch, color=color, linestyle="--", linewidth=0.8, alpha=0.7)
    ax.set_xlabel("env steps on the target run")
    ax.set_ylabel(f"{metric.replace('_', ' ')} (rolling mean of {window} episodes)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


TRACE_PANELS = (("fractional_success", "fractional success", 1.0), ("block_speed", "block speed (cm/s)", 100.0),
                ("goal_distance", "block to goal (cm)", 100.0), ("nearest_fingertip", "nearest fingertip (cm)", 100.0),
                ("torque_limited", "actuators at\ntorque limit", 1.0))


def plot_trace(trace: list[dict[str, float | str]], path: Path) -> None:
    """Per split, the median over episodes of each traced quantity against time, and its 10-90 % band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(TRACE_PANELS), 1, figsize=(7, 9), sharex=True)
    for index, split in enumerate(dict.fromkeys(str(row["split"]) for row in trace)):
        rows = [row for row in trace if row["split"] == split]
        steps = max(int(row["step"]) for row in rows)
        episodes = len({row["episode"] for row in rows})
        time = np.array([float(row["time"]) for row in rows[:steps]])
        for ax, (key, label, scale) in zip(axes, TRACE_PANELS):
            values = scale * np.array([float(row[key]) for row in rows]).reshape(episodes, steps)
            low, median, high = np.percentile(values, [10, 50, 90], axis=0)
            ax.plot(time, median, color=f"C{index}", label=f"{split} (median of {episodes} episodes, 10-90 %)")
            ax.fill_between(time, low, high, color=f"C{index}", alpha=0.2, linewidth=0)
            ax.set_ylabel(label, fontsize=8)
            ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="best")
    axes[-1].set_xlabel("time in the episode (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_evaluation(runs: list[Run], path: Path) -> bool:
    """Bars of in- and out-of-distribution fractional success per condition; False if nothing was evaluated."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    conditions = sorted({r.condition for r in runs if r.evaluation})
    splits = [s for s in ("in", "ood") if any(s in r.evaluation for r in runs)]
    if not conditions or not splits:
        return False
    fig, ax = plt.subplots(figsize=(max(5, 1.4 * len(conditions)), 3.8))
    width = 0.8 / len(splits)
    for j, split in enumerate(splits):
        means, errors = [], []
        for condition in conditions:
            values = [r.evaluation[split]["fractional_success_mean"] for r in runs
                      if r.condition == condition and split in r.evaluation]
            mean, low, high = metrics.mean_ci(values)
            means.append(mean)
            errors.append([mean - low, high - mean])
        x = np.arange(len(conditions)) + (j - (len(splits) - 1) / 2) * width
        ax.bar(x, means, width, yerr=np.array(errors).T, capsize=3, label=f"{split}-distribution")
    ax.set_xticks(np.arange(len(conditions)), conditions, rotation=20, ha="right", fontsize=7)
    ax.set_ylabel("last-step fractional success")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return True


def write_report(results: dict, runs: list[Run], args: argparse.Namespace, out: Path, has_eval: bool) -> Path:
    lines = [
        "# Transfer and curriculum comparison", "",
        f"Runs: {len(runs)} in {len(results)} conditions, from {', '.join(str(p) for p in args.dirs)}.", "",
        f"- Metric: `{args.metric}` per training episode, smoothed by a rolling mean of {args.window} episodes.",
        f"- Baseline: `{args.baseline}`." if args.baseline else "- Baseline: none given (differences omitted).",
        f"- Threshold: {args.threshold}, on the final curriculum stage's episodes (the whole run without a "
        "curriculum). A run that never reaches it counts with its length, and the mean is marked '>=' as a lower "
        "bound.",
        "- Source-task (pre-training) steps are " + ("added to time to threshold." if args.count_source_steps
                                                      else "not counted."),
        "- Earlier curriculum stages are " + ("dropped; steps count from the final stage's start."
                                              if args.target_stage_only else "part of the curve."),
        "- Values: mean across seeds [95 % t interval: one-sample for a condition's own values, Welch's for a "
        "difference from the baseline, the log ratio's for a ratio; n/a where one seed, or seeds that all agree, "
        "leave none]. Start: the first episodes of the final stage. Area: mean of the smoothed curve over the "
        "whole run.",
        "",
        "| condition | seeds | start | final | jump start | asymptotic gain | time to threshold (reached) | area | transfer ratio |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for condition, r in sorted(results.items()):
        ttt = "never" if not r["reached"] else f"{'' if r['reached'] == r['seeds'] else '>= '}{_ci(r['time_to_threshold'], 0)}"
        lines.append(
            f"| {condition} | {r['seeds']} | {_ci(r['start'])} | {_ci(r['final'])} | {_ci(r['jump_start'])} | "
            f"{_ci(r['asymptotic_gain'])} | {ttt} ({r['reached']}/{r['seeds']}) | {_ci(r['area'])} | "
            f"{_ci(r['transfer_ratio'])} |"
        )
    lines += ["", "![learning curves](learning_curves.png)", ""]
    levels = args.levels
    lines += ["## Learning speed per run", "",
              "Env steps and wall time until the rolling training curve (train) and a deterministic evaluation",
              f"during training (eval) first reached each level of `{args.metric}`; '-' where it never did.", "",
              "| run | " + " | ".join(f"{v:g}: train | {v:g}: eval" for v in levels) + " |",
              "|---|" + "---|---|" * len(levels)]

    def cell(steps: float | None, minutes: float | None) -> str:
        return "-" if steps is None else f"{steps / 1000:.0f} k, {minutes:.1f} min"

    for run in sorted(runs, key=lambda r: (r.condition, r.seed)):
        speed = learning_speed(run, levels, args.window)
        cells = [f"{cell(speed[v]['train_steps'], speed[v]['train_minutes'])} | "
                 f"{cell(speed[v]['eval_steps'], speed[v]['eval_minutes'])}" for v in levels]
        lines.append(f"| {run.condition} seed {run.seed} | " + " | ".join(cells) + " |")
    lines.append("")
    if has_eval:
        lines += ["## Evaluation (deterministic policy, fixed seeds)", "",
                  "| condition | split | fractional success | success rate | seeds |", "|---|---|---|---|---|"]
        for condition in sorted({r.condition for r in runs if r.evaluation}):
            for split in ("in", "ood"):
                group = [r.evaluation[split] for r in runs if r.condition == condition and split in r.evaluation]
                if group:
                    fs = metrics.mean_ci([g["fractional_success_mean"] for g in group])
                    sr = metrics.mean_ci([g["success_mean"] for g in group])
                    lines.append(f"| {condition} | {split} | {_ci(fs)} | {_ci(sr, 2)} | {len(group)} |")
        lines += ["", "![evaluation](evaluation.png)", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _levels(text: str) -> list[float]:
    try:
        levels = [float(v) for v in text.split(",")]
    except ValueError:
        levels = []
    if not levels or not all(math.isfinite(v) for v in levels):
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of numbers, e.g. 0.5,0.8,0.9 "
                                         "(or returns, with --metric return)")
    return levels


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trifinger_mj.analyze", description=__doc__.split("\n")[0])
    parser.add_argument("dirs", nargs="+", type=Path, help="run directories or a sweep directory")
    parser.add_argument("--baseline", help="the condition the others are compared with (e.g. the from-scratch runs)")
    parser.add_argument("--metric", default="fractional_success", choices=METRICS)
    parser.add_argument("--threshold", type=float, default=0.5, help="for time to threshold (default 0.5)")
    parser.add_argument("--levels", type=_levels, default="0.5,0.8,0.9", help="levels for the per-run learning speed table")
    parser.add_argument("--window", type=int, default=20, help="episodes in the rolling mean (default 20)")
    parser.add_argument("--count-source-steps", action="store_true", help="add pre-training steps to time to threshold")
    parser.add_argument("--target-stage-only", action="store_true", help="drop earlier curriculum stages")
    parser.add_argument("--out", type=Path, help="output directory (default: the first DIR/analysis)")
    args = parser.parse_args(argv)
    stop_with_launcher()  # under a study: stop when it dies
    try:
        runs = find_runs(args.dirs, args.metric, args.target_stage_only)
        if not runs:
            raise ValueError(f"no runs (folders with episodes.csv) under {[str(d) for d in args.dirs]}")
        results = analyze(runs, args.baseline, args.window, args.threshold, args.count_source_steps)
        out = args.out or args.dirs[0] / "analysis"
        check_creatable(out, "--out")
    except (ValueError, FolderError) as err:
        print(f"analyze: {err}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    plot_curves(runs, args.window, args.metric, out / "learning_curves.png")
    has_eval = plot_evaluation(runs, out / "evaluation.png")
    report = write_report(results, runs, args, out, has_eval)
    (out / "metrics.json").write_text(json.dumps(results, indent=2, default=float))
    print(report.read_text())
    print(f"wrote {report}, {out / 'metrics.json'} and figures")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
