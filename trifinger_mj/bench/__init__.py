"""Benchmark commands: `python -m trifinger_mj.bench env` and `python -m trifinger_mj.bench sac`."""
