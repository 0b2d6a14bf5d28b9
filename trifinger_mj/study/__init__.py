"""The paper's whole study from one command: `python -m trifinger_mj.study` (cli.py says what it does).

One module per phase, each importing only those above it:

- definition: the study file (conf/study/NAME.yaml) as checked data, and each condition's strategy
- plan: every run with its overrides, folder, budget, dependency and commands; jobs and sweeps
- state: what is on disk, how far each run and its evaluation got
- schedule: the time estimates
- progress: the text of --status and --dry-run
- export: a finished run's summaries into results/
- report: the findings report (docs/study.md) from results/ alone
- run: running the phases, `jobs` at a time, stopped on a signal
- cli: the command's arguments
"""
