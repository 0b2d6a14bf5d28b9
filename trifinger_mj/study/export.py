"""Export: what outlives the run folders. A finished run's small summaries (its binned learning curve, summary,
evaluation results, config; a pre-training run's networks) go to results/<study>/<group>/<condition>/seed=K/."""

from __future__ import annotations

import csv
import math
import os
import shlex
import shutil
from pathlib import Path
from typing import Any

import yaml

from trifinger_mj.study.plan import Plan, RunSpec
from trifinger_mj.study.state import eval_state, run_done, run_settings_problem, trained_steps
from trifinger_mj.yaml_files import load_yaml


CURVE_FIELDS = ("env_step", "episodes", "stage", "fractional_success", "mean_fractional_success", "success",
                "return", "length", "wall_time")


def binned_curve(rows: list[dict[str, str]], bin_episodes: int, max_rows: int) -> list[dict[str, Any]]:
    """The per-episode log in bins of `bin_episodes` consecutive episodes of one curriculum stage (more per bin
    if the run would have over `max_rows` bins): per bin, its last episode's env step and wall time, its number
    of episodes and stage, and the mean of each measure."""
    size = max(bin_episodes, math.ceil(len(rows) / max_rows)) if rows else bin_episodes
    bins, current = [], []

    def close() -> None:
        if current:
            n = len(current)
            out = {"env_step": int(current[-1]["env_step"]), "episodes": n, "stage": int(current[-1]["stage"]),
                   "wall_time": round(float(current[-1]["wall_time"]), 1)}
            for key in ("fractional_success", "mean_fractional_success", "success", "return", "length"):
                out[key] = float(f"{sum(float(r[key]) for r in current) / n:.5g}")
            bins.append(out)
            current.clear()

    for row in rows:
        if current and (len(current) >= size or row["stage"] != current[-1]["stage"]):
            close()
        current.append(row)
    close()
    return bins


def _write_if_changed(path: Path, data: bytes) -> bool:
    if path.exists() and path.read_bytes() == data:
        return False
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    tmp.replace(path)
    return True


TRANSFER_CHECKPOINT = "transfer.pt"  # a pre-training run's networks, exported: transfer.source for anyone


def export_run(plan: Plan, run: RunSpec) -> bool:
    """Copy a finished run's small summaries to results/<study>/<group>/<condition>/seed=K/; True if anything
    changed. The binned curve is what `analyze` and the report read in place of episodes.csv. A pre-training
    run also exports its final networks (transfer.pt, without optimizer state), so that a fine-tuning
    condition can be rerun from the study's own source agents on a fresh clone (not in a study that continues
    another: its sources are that study's, exported there)."""
    from trifinger_mj.agent.checkpoint import read_extra, save_parts

    out = plan.results_dir / run.export_key
    src = run.run_dir
    final = src / "checkpoints" / "final.pt"
    transfer = out / TRANSFER_CHECKPOINT
    summary = _portable((src / "summary.json").read_bytes())
    evaluated = eval_state(plan, run) == "done"  # results of an earlier final agent are not this run's
    eval_json = src / "eval" / "results.json"
    exported_eval = out / "eval" / "results.json"
    same_summary = (out / "summary.json").exists() and (out / "summary.json").read_bytes() == summary
    changed = False
    own_source = run.phase == "pretrain" and not plan.study.inherits(run.group, run.condition)
    if own_source and not (transfer.exists() and same_summary):
        save_parts(final, transfer, extra=_portable_object(read_extra(final)))
        changed = True
    if not evaluated and (out / "eval").exists():
        shutil.rmtree(out / "eval")
        changed = True
    unchanged = (same_summary and (out / "config.yaml").exists() and (out / "curve.csv").exists()
                 and (not evaluated or (exported_eval.exists()
                                        and exported_eval.read_bytes() == _portable(eval_json.read_bytes()))))
    if unchanged:
        return changed
    with open(src / "episodes.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    bins = binned_curve(rows, plan.study.results["bin_episodes"], plan.study.results["max_rows"])
    text = [",".join(CURVE_FIELDS)] + [",".join(str(b[k]) for k in CURVE_FIELDS) for b in bins]
    changed |= _write_if_changed(out / "curve.csv", ("\n".join(text) + "\n").encode())
    changed |= _write_if_changed(out / "summary.json", summary)
    for name in ("evaluations.csv",):
        if (src / name).exists():
            changed |= _write_if_changed(out / name, _portable((src / name).read_bytes()))
    for name in ("results.json", "results.csv"):
        if evaluated and (src / "eval" / name).exists():
            changed |= _write_if_changed(out / "eval" / name, _portable((src / "eval" / name).read_bytes()))
    extra = read_extra(final)
    record = extra.get("record") or extra.get("config") if isinstance(extra, dict) else None
    overrides = (src / ".hydra" / "overrides.yaml")
    config = {"run": {"key": run.key, "command": "python " + shlex.join(plan.train_command(run)[1:]),
                      "overrides": load_yaml(overrides) if overrides.exists() else None},
              "config": record}
    changed |= _write_if_changed(out / "config.yaml", _portable(yaml.safe_dump(config, sort_keys=False).encode()))
    return changed


def _portable(data: bytes) -> bytes:
    """Exported text with this machine's working directory cut from its paths: results/ is read on other
    machines, where `runs/...` means the same run and `/home/someone/...` nothing."""
    return data.replace(f"{Path.cwd().resolve()}{os.sep}".encode(), b"")


def _portable_object(value: Any) -> Any:
    """_portable for the strings of a checkpoint's record (a pickled dict, not text: transfer.pt)."""
    if isinstance(value, str):
        return _portable(value.encode()).decode()
    if isinstance(value, dict):
        return {k: _portable_object(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_portable_object(v) for v in value)
    return value


def run_export(plan: Plan, runs: list[RunSpec]) -> list[str]:
    """Export every finished run; returns problems (runs trained past the study's budget, which the report
    would leave out: their folders hold another experiment)."""
    done = [r for r in runs if run_done(r) and run_settings_problem(r) is None]  # an older study's run: not ours
    longer = [r for r in done if trained_steps(r) > r.total_steps]
    changed = sum(export_run(plan, r) for r in done if r not in longer)
    print(f"export: {len(done) - len(longer)} finished runs in {plan.results_dir} ({changed} updated)")
    return [f"{r.key}: trained to {trained_steps(r):,} env steps, past the study's {r.total_steps:,}; not exported "
            f"(move {r.run_dir} away to train it again at the study's budget)" for r in longer]
