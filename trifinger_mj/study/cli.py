"""python -m trifinger_mj.study NAME | --config PATH [--dry-run | --status | --report-only] [--select PATTERN]
    [--runs DIR] [--results DIR] [--docs DIR]

The paper's whole study from one command, defined as data in conf/study/NAME.yaml (the comments of
conf/study/small.yaml say what the file holds; TOP_KEYS in definition.py lists its keys): pre-training
runs, then the target-task runs (a fine-tuning run after the pre-training run it starts from), then `python -m
trifinger_mj.evaluate` on every run, then the export of each run's small summaries into results/NAME/ and
the findings report (docs/study.md for the small study, with its figures). Every run
is `python -m trifinger_mj.train -m <overrides>` through the configured Hydra launcher, so it lands in the
folder a single run of the same overrides uses, resumes by itself when it was interrupted, and is skipped
when it has finished (summary.json); an evaluation is skipped when its result file is newer than the run's
final checkpoint. Rerunning the command therefore continues where the last one stopped.

--dry-run lists every run with its command, status and dependency, and the estimated wall time, and writes
nothing; --status prints the progress summary only; --report-only rebuilds the report and figures from
results/ alone (a fresh clone without runs/ can do that).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from trifinger_mj.study import report
from trifinger_mj.study.definition import StudyError, load_study, study_path
from trifinger_mj.study.plan import build_plan, select
from trifinger_mj.study.progress import dry_run_text, summary_text
from trifinger_mj.study.run import acquire_locks, release_locks, run_study, study_locks
from trifinger_mj.study.state import stale_exports


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trifinger_mj.study", description=__doc__.split("\n\n")[1])
    parser.add_argument("name", nargs="?", help="a study in conf/study/ (small, paper, ...)")
    parser.add_argument("--config", type=Path, help="a study YAML file instead of a name")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--dry-run", action="store_true", help="list every run, its command and status; run nothing")
    mode.add_argument("--status", action="store_true", help="print the progress summary only")
    mode.add_argument("--report-only", action="store_true", help="rebuild the report and figures from the results")
    parser.add_argument("--select", help="only runs whose key matches (fnmatch, comma-separated), e.g. 'goal/*' or "
                        "'*/whole/*'; their pre-training runs come along")
    parser.add_argument("--runs", type=Path, help="where the runs go (default runs/study/<name>)")
    parser.add_argument("--results", type=Path, help="where the exported results go (default results/<name>)")
    parser.add_argument("--docs", type=Path, default=Path("docs"), help="where the report goes (default docs)")
    args = parser.parse_args(argv)
    if (args.name is None) == (args.config is None):
        parser.error("name a study (e.g. small) or give --config PATH, not both")
    try:
        study = load_study(args.config or study_path(args.name))
        runs_dir = args.runs or Path("runs") / "study" / study.name
        results_dir = args.results or Path("results") / study.name
        plan = build_plan(study, runs_dir, results_dir, args.docs,
                          use_cache=args.dry_run or args.status or args.report_only)
        if args.report_only:  # not while a study exports into these results or writes this report
            taken = acquire_locks(study_locks(plan)[1:])
            try:
                path = report.build_report(study, results_dir, args.docs, stale_exports(plan))
            finally:
                release_locks(taken)
            print(f"report: {path} (from {results_dir})")
            return 0
        runs = select(plan, args.select)
        if args.dry_run:
            print(dry_run_text(plan, runs))
            return 0
        if args.status:
            print(summary_text(plan, runs))
            return 0
        return run_study(plan, runs)
    except StudyError as err:
        print(f"study: {err}", file=sys.stderr)
        return 2
