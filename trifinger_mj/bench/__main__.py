"""python -m trifinger_mj.bench {env,sac,train,population,finetune,learning,compare} [options]; --help lists the benchmarks."""

from __future__ import annotations

import importlib
import sys

USAGE = "usage: python -m trifinger_mj.bench {env,sac,train,population,finetune,learning,compare} [--help] [options]"
BENCHMARKS = {  # each module's docstring, first line, shortened
    "env": "simulation speed: env steps/s with random actions and resets, raw mj_step/s, time outside MuJoCo",
    "sac": "SAC gradient updates/s: this agent, Stable-Baselines3's SAC, and the machine's matmul ceiling",
    "train": "where a training run's time goes: updates, acting, simulation, replay, evaluation, logging",
    "population": "env steps/s per member of K seeds trained in one process, against single runs",
    "finetune": "learning, not speed: does fine-tuning keep a source's level? transfer variants, tasks, seeds",
    "compare": "two groups of runs (e.g. two transfer settings from the same sources) on the study's endpoints, t tests",
    "learning": "learning per second: the SAC's options beside cpu_fast, the same wall time, two tasks, seeds",
}
HELP = "\n".join([
    USAGE, "", "Measures this machine; docs/benchmarks.md has the numbers and the commands behind them.", "",
    "benchmarks:", *(f"  {name:<12}{what}" for name, what in BENCHMARKS.items()), "",
    "python -m trifinger_mj.bench NAME --help: that benchmark's options.",
])


def main(argv: list[str]) -> int:
    if argv and argv[0] in ("-h", "--help"):
        print(HELP)
        return 0
    if not argv or argv[0] not in BENCHMARKS:
        if argv:
            print(f"unknown benchmark {argv[0]!r}; the benchmarks are {list(BENCHMARKS)}\n", file=sys.stderr)
        print(HELP, file=sys.stderr)
        return 2
    bench = importlib.import_module(f"trifinger_mj.bench.{argv[0]}")
    return bench.main(argv[1:]) or 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
