"""python -m trifinger_mj.bench {env,sac,train} [options]"""

from __future__ import annotations

import importlib
import sys

USAGE = "usage: python -m trifinger_mj.bench {env,sac,train} [--help] [options]"
BENCHMARKS = ("env", "sac", "train")


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in BENCHMARKS:
        print(USAGE, file=sys.stderr)
        return 2
    bench = importlib.import_module(f"trifinger_mj.bench.{argv[0]}")
    return bench.main(argv[1:]) or 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
