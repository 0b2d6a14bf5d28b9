"""Learning per second: the SAC's options beside today's cpu_fast, for the same wall time on three tasks.

Each variant trains on the fixed push and on the random-goal task, several seeds, one thread per run, two
runs at a time:

    python -m trifinger_mj.bench learning [--variants one_step,n_step3,layer_norm,layer_norm_utd1,crossq]
        [--tasks fixed,goal,mass] [--seeds 3] [--minutes 20] [--jobs 2] [--rate-steps 6000] [--final-episodes 100]
        [--out runs/learning] [--results results/learning] [--report-only]

The wall budget becomes a step budget per variant: first each variant trains --rate-steps env steps on the
fixed push, and its env steps/s after learning starts, times --minutes, is its total_steps (out/budgets.json
keeps them, so a rerun trains to the same budgets). A step budget rather than a stop signal at the wall time
lets each run's learning rate fall over its whole run, as cpu_fast's schedule is meant to. Every run is a
`python -m trifinger_mj.train ... torch_threads=1` subprocess, --jobs at a time, evaluated during training
every 10 k steps on 20 episodes and at the end on --final-episodes held-out episodes
(`python -m trifinger_mj.evaluate RUN --episodes 100 --splits in --seed 20000`). Rerunning the command
resumes: finished runs are skipped, stopped ones resume from their checkpoints (Ctrl-C or a SIGTERM stops
the runs at their next episode's end). Each finished and evaluated run is exported at once into
results/learning/runs/TASK/VARIANT/seed=N/ (its measures in measured.json, its config and evaluations) and
the budgets into results/learning/budgets.json, so a rerun on a fresh clone, without runs/, trains only what
was not exported. Reported per task and variant, for every run the results folder holds: env steps/s, the
wall time and env steps until an evaluation first reached each threshold (median over seeds), and the final
evaluation; as markdown tables (printed and results/learning/table.md) and CSVs (runs.csv, summary.csv).

The rate runs also check that the n-step returns reached the run: an n-step run whose replay buffer holds
one-step returns stops the command (the training loop must pass agent.n_step and agent.gamma to its
ReplayBuffer). The other options live in the agent, which the run builds from its agent settings.
"""

from __future__ import annotations

import argparse
import csv
import json
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np
import torch

from trifinger_mj.bench import choices
from trifinger_mj.lifetime import child_env
from trifinger_mj.yaml_files import load_yaml

EVAL_EVERY, EVAL_EPISODES = 10_000, 20  # during training, on the evaluation seeds of the run's config
HELD_OUT_SEED = 20_000  # the final evaluation's first seed: episodes no evaluation during training saw
# Every run checkpoints its replay buffer: a stopped bench resumes its runs exactly, and check_options
# reads what a rate run stored.
SHARED = ["torch_threads=1", "quiet=true", "save_replay=true", f"eval.every={EVAL_EVERY}",
          f"eval.episodes={EVAL_EPISODES}"]
RATE_SHARED = ["torch_threads=1", "quiet=true", "save_replay=true", "eval.every=0", "eval.episodes=1"]
TASKS = {  # name: (overrides, thresholds on the evaluations' fractional success)
    "fixed": (["task=fixed_quick"], (0.5, 0.8, 0.9)),  # the default run's task
    "goal": (["+experiment=small/baseline", "task=goal", "task.env.max_target_step=0.03", "agent.lr=0.001",
              "agent.lr_final=0.0001"], (0.3, 0.5)),
    "mass": (["+experiment=small/baseline", "task=mass", "task.env.max_target_step=0.03", "agent.lr=0.001",
              "agent.lr_final=0.0001"], (0.3, 0.6)),
}
CROSSQ = ["agent.crossq=true", "agent.critic_layer_norm=false", "agent.tau=1.0", "agent.policy_delay=3",
          "agent.adam_beta1=0.5"]
# Each variant names its critic's layer norm, so that it measures the same learner whatever cpu_fast adopts
# (layer norm since 2026-12-24).
VARIANTS = {  # name: (what it is, overrides of cpu_fast); the default list trains the first five
    "one_step": ("cpu_fast with one-step returns, as it was until 2026-12-18: [128, 128], batch 128, half an "
                 "update per env step", ["agent.n_step=1", "agent.critic_layer_norm=false"]),
    "n_step3": ("cpu_fast from 2026-12-18 to 2026-12-24: 3-step returns", ["agent.n_step=3",
                                                                             "agent.critic_layer_norm=false"]),
    "layer_norm": ("layer-normalised critics (RLPD)", ["agent.critic_layer_norm=true"]),
    "layer_norm_utd1": ("layer-normalised critics, one update per env step",
                        ["agent.critic_layer_norm=true", "agent.updates_per_step=1.0"]),
    "crossq": ("CrossQ: batch-renormalised critic, no target network, actor every 3rd update, Adam beta1 0.5",
               CROSSQ),
    "crossq_utd1": ("CrossQ at its own rate, one critic update per env step", [*CROSSQ, "agent.updates_per_step=1.0"]),
    "n_step3_layer_norm": ("3-step returns and layer-normalised critics",
                           ["agent.n_step=3", "agent.critic_layer_norm=true"]),
    "utd1_batch64": ("cpu_fast with twice the updates at half the batch", ["agent.updates_per_step=1.0",
                                                                            "agent.batch_size=64",
                                                                            "agent.critic_layer_norm=false"]),
}
DEFAULT_VARIANTS = ["one_step", "n_step3", "layer_norm", "layer_norm_utd1", "crossq"]


# --- budgets -------------------------------------------------------------------------------------------


def train_command(overrides: Sequence[str], out_dir: Path, total_steps: int, seed: int,
                  shared: Sequence[str] = tuple(SHARED)) -> list[str]:
    return [sys.executable, "-m", "trifinger_mj.train", *shared, *overrides, f"total_steps={total_steps}",
            f"seed={seed}", f"out_dir={out_dir}"]


def run_folder(out_dir: Path, seed: int) -> Path | None:
    """Where train put the run of `seed` under `out_dir` (Hydra names the folder after the overrides)."""
    found = sorted(out_dir.glob(f"*/seed={seed}"))
    return found[0] if found else None


def rate_command(folder: Path, variant: str, steps: int) -> list[str]:
    return train_command([*TASKS["fixed"][0], *VARIANTS[variant][1]], folder, steps, 0, RATE_SHARED)


def learning_rate_of(run: Path) -> float:
    """Env steps/s of a run from the end of its warm-up (agent.learning_starts) to its last episode."""
    starts = load_yaml(run / "config.yaml")["agent"]["learning_starts"]
    steps, wall = episode_clock(run)
    after = steps >= starts
    if after.sum() < 2:
        raise ValueError(f"{run} has fewer than two episodes after learning starts ({starts:,} env steps); "
                         "give --rate-steps more")
    return float((steps[after][-1] - steps[after][0]) / (wall[after][-1] - wall[after][0]))


def check_options(run: Path) -> str | None:
    """Why a rate run did not train with its agent settings, or None: its replay buffer shows the returns."""
    n_step = load_yaml(run / "config.yaml")["agent"]["n_step"]
    stored = torch.load(run / "checkpoints" / "replay.pt", weights_only=True).get("n_step", 1)
    if stored != n_step:
        return (f"{run}: agent.n_step={n_step} but its replay buffer stored {stored}-step returns: the training "
                "loop (trifinger_mj/training.py, Run.start) must build its ReplayBuffer with n_step=cfg.n_step, "
                "gamma=cfg.gamma")
    return None


def known_budgets(out: Path, results: Path) -> dict[str, dict]:
    """The budgets measured so far: those exported into the results folder, then any only in out/."""
    known = {}
    for path in (out / "budgets.json", results / "budgets.json"):
        if path.exists():
            known |= json.loads(path.read_text())
    return known


def step_budget(rate: float, minutes: float) -> int:
    return max(1000, int(rate * minutes * 60) // 1000 * 1000)


def budgets(out: Path, results: Path, variants: Sequence[str], minutes: float, rate_steps: int,
            jobs: int) -> dict[str, dict]:
    """Each variant's rate and step budget, measured once and kept in out/ and results/budgets.json.

    Variants added to budgets measured earlier (another day, perhaps a faster or busier machine) are
    measured beside a new rate run of a variant budgeted then, the reference, and their rates scaled by the
    reference's rate then over its rate now: every budget stays the same wall time on one machine."""
    known = known_budgets(out, results)
    clash = [v for v in variants if v in known and known[v]["minutes"] != minutes]
    if clash:
        raise ValueError(f"{results / 'budgets.json'} budgets {clash} for {known[clash[0]]['minutes']} minutes, "
                         f"not {minutes}: rerun with that --minutes or choose another --out and --results")
    todo = [v for v in variants if v not in known]
    if not todo:
        return {v: known[v] for v in variants}
    folders = {v: out / "rates" / v for v in todo}
    reference = next((v for v in ("n_step3", *VARIANTS) if v in known), None)
    if reference is not None:  # its own folder per set of variants it is measured beside
        folders[reference] = out / "rates" / f"{reference}-beside-{'+'.join(todo)}"
    run_all([(f"rate/{folder.name}", iter([rate_command(folder, v, rate_steps)])) for v, folder in folders.items()],
            jobs, out / "logs")
    rates, problems = {}, []
    for v, folder in folders.items():
        run = run_folder(folder, 0)
        if run is None or not (run / "summary.json").exists():
            raise RuntimeError(f"the rate run of {v} did not finish; see {out / 'logs' / f'rate_{folder.name}.log'}")
        problem = check_options(run)
        if problem:
            problems.append(problem)
        else:
            rates[v] = learning_rate_of(run)
    if problems:
        raise RuntimeError("\n".join(problems))
    scale = 1.0 if reference is None else known[reference]["rate"] / rates[reference]
    for v in todo:
        known[v] = {"rate": rates[v] * scale, "minutes": minutes, "total_steps": step_budget(rates[v] * scale, minutes)}
        if reference is not None:
            known[v] |= {"measured_rate": rates[v], "reference": reference, "reference_rate_now": rates[reference]}
    for folder in (out, results):
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "budgets.json").write_text(json.dumps(known, indent=2, sort_keys=True) + "\n")
    return {v: known[v] for v in variants}


# --- running ----------------------------------------------------------------------------------------


def trained(run: Path | None, total_steps: int) -> bool:
    if run is None or not (run / "summary.json").exists():
        return False
    return json.loads((run / "summary.json").read_text())["env_steps"] >= total_steps


def evaluated(run: Path, episodes: int) -> bool:
    path = run / "eval" / "results.json"
    if not path.exists():
        return False
    meta = json.loads(path.read_text())["meta"]
    return meta["episodes"] == episodes and meta["seed"] == HELD_OUT_SEED


def run_commands(out: Path, results: Path, task: str, variant: str, seed: int, total_steps: int,
                 episodes: int) -> Iterator[list[str]]:
    """A run's commands still to do, in order: train (or resume) it, then its final evaluation; then it is
    exported. Nothing where the results folder holds it already. Lazy: each step is looked for once the one
    before it has finished."""
    if exported_record(results, task, variant, seed, total_steps, episodes) is not None:
        return
    out_dir = out / task / variant
    if not trained(run_folder(out_dir, seed), total_steps):
        yield train_command([*TASKS[task][0], *VARIANTS[variant][1]], out_dir, total_steps, seed)
    run = run_folder(out_dir, seed)
    if run is not None and not evaluated(run, episodes):
        yield [sys.executable, "-m", "trifinger_mj.evaluate", str(run), "--episodes", str(episodes), "--splits", "in",
               "--seed", str(HELD_OUT_SEED)]
    if run is not None and trained(run, total_steps) and evaluated(run, episodes):
        export_run(run, results, task, variant, seed, episodes)


def run_all(jobs: list[tuple[str, Iterator[list[str]]]], parallel: int, logs: Path) -> None:
    """Each job's commands one after another, `parallel` jobs at a time; a failed command ends its job.
    A stop signal (Ctrl-C, SIGTERM) stops the running commands (train checkpoints first) and raises."""
    logs.mkdir(parents=True, exist_ok=True)
    pending, running = list(jobs), []  # running: (name, commands, process, started)
    previous = signal.signal(signal.SIGTERM, _interrupt)

    def start(name: str, commands: Iterator[list[str]]) -> bool:
        command = next(commands, None)
        if command is None:
            return False
        log = logs / f"{name.replace('/', '_')}.log"
        with log.open("a") as f:
            running.append((name, commands, subprocess.Popen(command, stdout=f, stderr=subprocess.STDOUT, env=child_env()),
                            time.monotonic()))
        print(f"started  {name} ({command[2]}; {len(pending)} waiting); log {log}", flush=True)
        return True

    try:
        while pending or running:
            while pending and len(running) < parallel:
                start(*pending.pop(0))
            time.sleep(1)
            for entry in list(running):
                name, commands, process, started = entry
                if process.poll() is None:
                    continue
                running.remove(entry)
                minutes = (time.monotonic() - started) / 60
                if process.returncode:
                    what = "stopped " if process.returncode == 143 else "FAILED  "  # 143: train stopped by a signal
                    print(f"{what} {name} (exit {process.returncode}) after {minutes:.1f} min", flush=True)
                elif not start(name, commands):
                    print(f"finished {name} in {minutes:.1f} min", flush=True)
    except KeyboardInterrupt:
        for _, _, process, _ in running:
            process.send_signal(signal.SIGTERM)
        for _, _, process, _ in running:
            process.wait(timeout=120)
        print("stopped; rerun the same command to resume", file=sys.stderr)
        raise
    finally:
        signal.signal(signal.SIGTERM, previous)


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt  # a SIGTERM stops the runs as Ctrl-C does


# --- exporting --------------------------------------------------------------------------------------


def relative(run: Path) -> str:
    """A run's folder as exported: relative to the working directory, so no machine's paths are kept."""
    try:
        return run.resolve().relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return "/".join(run.parts[-4:])  # task/variant/run name/seed=N under --out


def record_folder(results: Path, task: str, variant: str, seed: int) -> Path:
    return results / "runs" / task / variant / f"seed={seed}"


def export_run(run: Path, results: Path, task: str, variant: str, seed: int, episodes: int) -> Path:
    """Write a finished, evaluated run's measures (measured.json), config and evaluations into the results
    folder: the small files its rows of the tables are built from, which outlive runs/."""
    folder = record_folder(results, task, variant, seed)
    folder.mkdir(parents=True, exist_ok=True)
    record = {"task": task, "variant": variant, "seed": seed, "run": relative(run),
              **measure_run(run, TASKS[task][1], episodes)}
    record["reached"] = {str(t): list(r) for t, r in record["reached"].items()}
    for name in ("config.yaml", "evaluations.csv"):
        (folder / name).write_bytes((run / name).read_bytes())
    (folder / "measured.json").write_text(json.dumps(record, indent=2) + "\n")
    return folder


def read_record(folder: Path) -> dict:
    record = json.loads((folder / "measured.json").read_text())
    record["reached"] = {float(t): tuple(r) for t, r in record["reached"].items()}
    return record


def exported_record(results: Path, task: str, variant: str, seed: int, total_steps: int, episodes: int) -> dict | None:
    """The exported measures of a run trained to `total_steps` and evaluated on `episodes` episodes, or None."""
    folder = record_folder(results, task, variant, seed)
    if not (folder / "measured.json").exists():
        return None
    record = read_record(folder)
    done = record["env_steps"] >= total_steps and record["final_episodes"] == episodes
    return record if done else None


# --- measuring --------------------------------------------------------------------------------------


def episode_clock(run: Path) -> tuple[np.ndarray, np.ndarray]:
    """The env step and wall time (s) at each training episode's end."""
    with (run / "episodes.csv").open() as f:
        rows = [(int(r["env_step"]), float(r["wall_time"])) for r in csv.DictReader(f)]
    return np.array([s for s, _ in rows]), np.array([w for _, w in rows])


def measure_run(run: Path, thresholds: Sequence[float], episodes: int) -> dict:
    """One finished run: its rate, when its evaluations first reached each threshold, its final evaluation."""
    summary = json.loads((run / "summary.json").read_text())
    steps, wall = episode_clock(run)
    with (run / "evaluations.csv").open() as f:
        evals = [(int(r["env_step"]), float(r["fractional_success_mean"])) for r in csv.DictReader(f)]
    reached = {}
    for threshold in thresholds:
        step = next((s for s, value in evals if value >= threshold), None)
        # An evaluation runs at an episode's end: the episode clock says when (before the evaluation's own time).
        reached[threshold] = (step, float(np.interp(step, steps, wall)) / 60) if step is not None else (None, None)
    final = json.loads((run / "eval" / "results.json").read_text())["splits"]["in"] if evaluated(run, episodes) else {}
    return {"env_steps": summary["env_steps"], "wall_minutes": summary["wall_time_s"] / 60,
            "steps_per_s": summary["env_steps"] / summary["wall_time_s"], "reached": reached,
            "final": final.get("fractional_success_mean"), "final_success": final.get("success_mean"),
            "final_episodes": episodes if final else None}


def measure(out: Path, results: Path, task: str, variant: str, seeds: int, total_steps: int,
            episodes: int) -> list[dict]:
    """The finished runs of a task and variant: exported ones from the results folder, the rest (trained,
    perhaps not yet evaluated) from out/."""
    runs = []
    for seed in range(seeds):
        record = exported_record(results, task, variant, seed, total_steps, episodes)
        run = run_folder(out / task / variant, seed)
        if record is not None:
            runs.append(record)
        elif trained(run, total_steps):
            runs.append({"task": task, "variant": variant, "seed": seed, "run": relative(run),
                         **measure_run(run, TASKS[task][1], episodes)})
    return runs


def reported(results: Path, asked: Sequence[str], known: Sequence[str], level: int) -> list[str]:
    """The tasks (level 0) or variants (level 1) to tabulate: those asked for and those the results folder
    holds runs of (runs/TASK/VARIANT/seed=N), in the order of `known`."""
    held = {seed.relative_to(results / "runs").parts[level] for seed in (results / "runs").glob("*/*/seed=*")}
    return [k for k in known if k in asked or k in held]


def median_time(runs: list[dict], threshold: float) -> tuple[float, float, int]:
    """Median minutes and env steps to a threshold over the seeds (one that never reached it counts as the
    slowest: inf where the median seed did not), and how many seeds reached it."""
    minutes = sorted(r["reached"][threshold][1] if r["reached"][threshold][0] is not None else np.inf for r in runs)
    steps = sorted(r["reached"][threshold][0] if r["reached"][threshold][0] is not None else np.inf for r in runs)
    return float(np.median(minutes)), float(np.median(steps)), int(np.isfinite(minutes).sum())


def summarize(task: str, variant: str, runs: list[dict], budget: dict) -> list[dict]:
    """summary.csv's rows for one task and variant: one per threshold."""
    finals = [r["final"] for r in runs if r["final"] is not None]
    base = {"task": task, "variant": variant, "seeds": len(runs), "budget_minutes": budget["minutes"], "rate": budget["rate"],
            "budget_steps": budget["total_steps"], "wall_minutes": np.mean([r["wall_minutes"] for r in runs]),
            "env_steps_per_s": np.mean([r["steps_per_s"] for r in runs]),
            "final_fractional_success": np.mean(finals) if finals else None,
            "final_fractional_success_sd": np.std(finals, ddof=1) if len(finals) > 1 else 0.0 if finals else None,
            "final_success_rate": np.mean([r["final_success"] for r in runs if r["final"] is not None]) if finals else None,
            "final_seeds": len(finals)}
    rows = []
    for threshold in TASKS[task][1]:
        minutes, steps, count = median_time(runs, threshold)
        # Wall minutes depend on what else ran beside; minutes at the rate measured alone compare variants.
        rows.append({**base, "threshold": threshold, "minutes_to_threshold": minutes, "steps_to_threshold": steps,
                     "minutes_at_rate": steps / budget["rate"] / 60, "seeds_reaching": count})
    return rows


def table(task: str, rows: list[dict]) -> str:
    thresholds = TASKS[task][1]
    lines = [f"**{task}** (median over seeds of the first evaluation during training at or above each level, in env "
             "steps and in minutes at the variant's rate measured alone; -: the median seed never reached it)", "",
             "| variant | seeds | env steps/s in the runs | budget: min at the rate alone, env steps | "
             + " | ".join(f"{t}" for t in thresholds)
             + " | final: fractional success (held-out episodes) | success rate |",
             "|---|---|---|---|" + "---|" * len(thresholds) + "---|---|"]
    for variant in dict.fromkeys(r["variant"] for r in rows):
        mine = [r for r in rows if r["variant"] == variant]
        first = mine[0]
        cells = []
        for r in mine:
            when = "-" if not np.isfinite(r["minutes_to_threshold"]) else \
                f"{r['steps_to_threshold'] / 1000:.0f} k, {r['minutes_at_rate']:.1f} min"
            cells.append(f"{when} ({r['seeds_reaching']}/{r['seeds']})")
        final = "not evaluated" if first["final_fractional_success"] is None else \
            f"{first['final_fractional_success']:.3f} +- {first['final_fractional_success_sd']:.3f} ({first['final_seeds']} seeds)"
        rate = "" if first["final_success_rate"] is None else f"{first['final_success_rate']:.2f}"
        lines.append(f"| {variant} | {first['seeds']} | {first['env_steps_per_s']:.0f} | {first['budget_minutes']:g} "
                     f"at {first['rate']:.0f}/s, {first['budget_steps'] / 1000:.0f} k ({first['wall_minutes']:.1f} min "
                     "run) | "
                     + " | ".join(cells) + f" | {final} | {rate} |")
    return "\n".join(lines)


def write_csv(path: Path, rows: list[dict]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, list(rows[0]))
        writer.writeheader()
        for row in rows:
            # Empty where a median seed never reached a threshold (inf) or nothing was measured (None).
            writer.writerow({k: ("" if v is None or v == np.inf else f"{v:.6g}" if isinstance(v, float) else v)
                             for k, v in row.items()})


def run_rows(runs: list[dict]) -> list[dict]:
    """runs.csv: one row per run and threshold."""
    rows = []
    for r in runs:
        for threshold, (steps, minutes) in r["reached"].items():
            rows.append({k: r[k] for k in ("task", "variant", "seed", "env_steps", "wall_minutes", "steps_per_s")}
                        | {"threshold": threshold, "steps_to_threshold": steps, "minutes_to_threshold": minutes,
                           "final_fractional_success": r["final"], "final_success_rate": r["final_success"],
                           "run": r["run"]})
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trifinger_mj.bench learning", description=__doc__.split("\n")[0])
    parser.add_argument("--variants", default=",".join(DEFAULT_VARIANTS), help=f"of {list(VARIANTS)}")
    parser.add_argument("--tasks", default=",".join(TASKS))
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--minutes", type=float, default=20.0, help="wall budget per run (default 20)")
    parser.add_argument("--jobs", type=int, default=2, help="runs at a time, one thread each (default 2)")
    parser.add_argument("--rate-steps", type=int, default=6000, help="env steps of each variant's rate run")
    parser.add_argument("--final-episodes", type=int, default=100, help="held-out episodes of the final evaluation")
    parser.add_argument("--out", type=Path, default=Path("runs/learning"))
    parser.add_argument("--results", type=Path, default=Path("results/learning"))
    parser.add_argument("--report-only", action="store_true", help="measure what has finished, train nothing")
    args = parser.parse_args(argv)
    variants, tasks = choices(parser, "variant", args.variants, VARIANTS), choices(parser, "task", args.tasks, TASKS)
    for name in ("seeds", "jobs", "rate_steps", "final_episodes"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be a positive integer")
    if args.minutes <= 0:
        parser.error("--minutes must be positive")

    if args.report_only:
        plan = known_budgets(args.out, args.results)
    else:
        runs = len(tasks) * len(variants) * args.seeds
        print(f"{runs} runs of {args.minutes:g} min, {args.jobs} at a time: about "
              f"{runs * args.minutes / args.jobs / 60:.1f} h of training, after the rate runs", flush=True)
        try:
            plan = budgets(args.out, args.results, variants, args.minutes, args.rate_steps, args.jobs)
            print("budgets: " + ", ".join(f"{v} {plan[v]['total_steps'] / 1000:.0f} k env steps "
                                          f"({plan[v]['rate']:.0f} steps/s)" for v in variants), flush=True)
            jobs = [(f"{t}/{v}/seed={s}", run_commands(args.out, args.results, t, v, s, plan[v]["total_steps"],
                                                        args.final_episodes))
                    for s in range(args.seeds) for t in tasks for v in variants]
            run_all(jobs, args.jobs, args.out / "logs")
            plan = known_budgets(args.out, args.results)
        except (ValueError, RuntimeError) as err:
            print(f"bench learning: {err}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            return 143
    every_run, summary, tables = [], [], []
    for task in reported(args.results, tasks, list(TASKS), 0):
        rows = []
        for variant in [v for v in reported(args.results, variants, list(VARIANTS), 1) if v in plan]:
            runs = measure(args.out, args.results, task, variant, args.seeds, plan[variant]["total_steps"],
                           args.final_episodes)
            if runs:
                every_run += runs
                rows += summarize(task, variant, runs, plan[variant])
        if rows:
            summary += rows
            tables.append(table(task, rows))
    if not summary:
        print("nothing has finished yet", file=sys.stderr)
        return 1
    args.results.mkdir(parents=True, exist_ok=True)
    write_csv(args.results / "summary.csv", summary)
    write_csv(args.results / "runs.csv", run_rows(every_run))
    text = "\n\n".join(tables) + "\n"
    (args.results / "table.md").write_text(text)
    print("\n" + text + f"\nresults in {args.results}/ (table.md, summary.csv, runs.csv)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
