"""The grasp sources' held-out evaluations as one table, and whether each group of seeds grasps.

    python tools/grasp_summary.py RUN_DIR [RUN_DIR ...] --out results/grasp_still/summary.csv [--alpha 0.025]

Each RUN_DIR is one seed's run (.../seed=K), evaluated with `python -m trifinger_mj.evaluate RUN_DIR --splits in
--episodes 100 --seed 20000`; its eval/results.json gives one row: the seed, env steps, the grasp reward
preset, the grasp measures and the return of each of Eqn 3's terms (blank where an older evaluation lacks
them). Printed per group of runs with the same reward and env steps: the one-sample t of the seeds' grasp
success against 0, two-sided at `--alpha` (docs/research_log.md registers the endpoint).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path


from trifinger_mj.stats import one_sample
from trifinger_mj.yaml_files import load_yaml

MEASURES = ("grasp_success", "tips_on_block", "enclosed_share", "block_displacement", "block_path", "lift_max",
            "return", "return_distance", "return_block_motion", "return_approach")


def run_row(run_dir: Path) -> dict[str, object]:
    """One seed's row from its run folder; a clear error if it was not evaluated on the grasp task."""
    results_path = run_dir / "eval" / "results.json"
    if not results_path.is_file():
        raise SystemExit(f"{run_dir}: no eval/results.json; run `python -m trifinger_mj.evaluate '{run_dir}' "
                         f"--splits in --episodes 100 --seed 20000` first")
    results = json.loads(results_path.read_text())
    if results["meta"].get("task") != "grasp" or "in" not in results["splits"]:
        raise SystemExit(f"{results_path}: not an in-distribution evaluation of a grasp run "
                         f"(task {results['meta'].get('task')!r}, splits {sorted(results['splits'])})")
    config = load_yaml(run_dir / "config.yaml")
    summary = json.loads((run_dir / "summary.json").read_text())
    split = results["splits"]["in"]
    return {"seed": config["seed"], "env_steps": summary["env_steps"],
            "reward": config["task"]["env"].get("reward") or "paper", "episodes": results["meta"]["episodes"],
            **{f"{m}_mean": round(split[f"{m}_mean"], 4) if f"{m}_mean" in split else "" for m in MEASURES}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python tools/grasp_summary.py", description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="one seed's run folder each (.../seed=K)")
    parser.add_argument("--out", type=Path, required=True, help="the CSV to write")
    parser.add_argument("--alpha", type=float, default=0.05, help="two-sided level of each group's test")
    args = parser.parse_args(argv)
    if not 0 < args.alpha < 1:
        parser.error(f"--alpha must be in (0, 1), got {args.alpha}")
    rows = sorted((run_row(run) for run in args.runs), key=lambda r: (r["reward"], r["env_steps"], r["seed"]))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with open(args.out, "w", newline="") as f:
        writer = csv.DictWriter(f, list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    groups: dict[tuple[str, int], list[float]] = {}
    for row in rows:
        groups.setdefault((row["reward"], row["env_steps"]), []).append(float(row["grasp_success_mean"]))
    for (reward, steps), success in groups.items():
        test = one_sample(success, confidence=1 - args.alpha)
        if math.isnan(test.p):  # one seed, or every seed alike: a t test has no spread to go by
            verdict = "one seed: no spread to test" if len(success) == 1 else \
                f"no spread to test ({len(success)} seeds, all {success[0]:.2f})"
        else:
            verdict = "grasps" if test.p < args.alpha else "does not measurably grasp"
        print(f"{reward} reward, {steps:,} env steps, {len(success)} seeds: grasp success "
              f"{', '.join(f'{s:.2f}' for s in success)}; mean {test.effect:.3f} [{test.low:+.3f}, {test.high:+.3f}], "
              f"p = {test.p:.3g} (one-sample t, {1 - args.alpha:.1%} interval): {verdict}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
