"""Two groups of runs on the study's endpoints: python -m trifinger_mj.bench compare A B [--paired] [--out FILE]

A and B are folders of `seed=K` runs (a study's exports under results/, or run folders under runs/). Per
seed: the jump start (the zero-shot evaluation before any update), the late level (the training curve's
mean over the last 30 % of the budget, the study's `late`), the mean evaluation during training over the
last 60 % (bench finetune's endpoint) and the final 100-episode evaluations in and out of distribution.
Each endpoint is compared as mean(A) - mean(B) with a paired t over the seeds both have (--paired: the
groups share their sources seed by seed) or Welch's t, and each group's late level against its own jump
start (a paired t: does the fine-tuning build on what it loaded?). Prints a Markdown table; --out writes it.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from trifinger_mj import analyze, metrics, stats
from trifinger_mj.paths import FolderError, check_creatable

ENDPOINTS = {  # name: what it is
    "jump": "zero-shot, before any update",
    "late": "training curve, last 30 %",
    "late_eval": "evaluations during training, last 60 %",
    "in": "final evaluation, in distribution",
    "ood": "final evaluation, out of distribution",
}


def endpoints(run: analyze.Run, budget: float) -> dict[str, float]:
    """The endpoints one run has (a run without a zero-shot evaluation or a final one lacks those)."""
    out = {"late": metrics.window_mean(run.steps, run.values, 0.7 * budget, budget)}
    zero_shot = run.summary.get("transfer", {}).get("zero_shot")
    if zero_shot:
        out["jump"] = float(zero_shot["fractional_success_mean"])
    late_eval = [value for step, value in run.eval_curve if 0.4 * budget < step <= budget]
    if late_eval:
        out["late_eval"] = float(np.mean(late_eval))
    for split in ("in", "ood"):
        if split in run.evaluation:
            out[split] = float(run.evaluation[split]["fractional_success_mean"])
    return out


def group(folder: Path) -> tuple[dict[int, dict[str, float]], float]:
    """{seed: endpoints} of the runs in `folder`, and their budget (the longest run's env steps)."""
    runs = analyze.find_runs([folder], "fractional_success")
    if not runs:
        raise ValueError(f"{folder} holds no runs (seed=K folders with curve.csv or episodes.csv)")
    budget = max(float(r.summary.get("env_steps") or r.steps[-1]) for r in runs)
    return {r.seed: endpoints(r, budget) for r in runs}, budget


def _cell(values: list[float]) -> str:
    return f"{np.mean(values):.3f} ({' / '.join(f'{v:.2f}' for v in values)})" if values else "-"


def _comparison(result: stats.Comparison) -> str:
    if result.se == 0:
        return f"{result.effect:+.3f} (the same in every seed)"
    if math.isnan(result.low):
        return f"{result.effect:+.3f} (too few seeds for an interval)"
    return (f"{result.effect:+.3f} [{result.low:+.3f}, {result.high:+.3f}], p = {result.p:.3f}, "
            f"detectable {result.detectable:.3f}")


def compare(a: Path, b: Path, paired: bool) -> str:
    groups = {}
    for name, folder in (("A", a), ("B", b)):
        groups[name], budget = group(folder)
    test = "paired t over the seeds both have" if paired else "Welch's t"
    lines = [f"A: `{a}`, B: `{b}`; seeds A {sorted(groups['A'])}, B {sorted(groups['B'])}; {budget:,.0f} env "
             f"steps; A - B by {test}, 95 % intervals, the effect 80 % power detects at 5 %", "",
             "| endpoint | A: mean (seeds) | B: mean (seeds) | A - B |", "|---|---|---|---|"]
    for endpoint, what in ENDPOINTS.items():
        has = {name: {s for s, v in runs.items() if endpoint in v} for name, runs in groups.items()}
        if paired:
            has["A"] = has["B"] = has["A"] & has["B"]
        va, vb = ([groups[name][s][endpoint] for s in sorted(has[name])] for name in ("A", "B"))
        if not va and not vb:
            continue
        result = (stats.paired(va, vb) if paired else stats.welch(va, vb)) if va and vb else None
        lines.append(f"| {endpoint}: {what} | {_cell(va)} | {_cell(vb)} | "
                     f"{_comparison(result) if result else '-'} |")
    lines += ["", "| group | late - jump (paired over its seeds) |", "|---|---|"]
    for name in ("A", "B"):
        both = [v for _, v in sorted(groups[name].items()) if "jump" in v]
        if both:
            lines.append(f"| {name} | {_comparison(stats.paired([v['late'] for v in both], [v['jump'] for v in both]))} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trifinger_mj.bench compare", description=__doc__.split("\n")[0])
    parser.add_argument("a", type=Path, help="a folder of seed=K runs")
    parser.add_argument("b", type=Path, help="the folder to compare it with")
    parser.add_argument("--paired", action="store_true", help="seed K of A and of B share a source: paired t")
    parser.add_argument("--out", type=Path, help="also write the table here")
    args = parser.parse_args(argv)
    try:
        table = compare(args.a, args.b, args.paired)
        if args.out:
            check_creatable(args.out.parent, "--out's folder")
    except (ValueError, FolderError) as err:  # one line, naming the file: not the usage text
        print(f"bench compare: {err}", file=sys.stderr)
        return 2
    print(table, end="")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(table)
    return 0


if __name__ == "__main__":
    sys.exit(main())
