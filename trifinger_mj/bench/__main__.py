"""python -m trifinger_mj.bench {env,sac} [options]"""

from __future__ import annotations

import sys

USAGE = "usage: python -m trifinger_mj.bench {env,sac} [--help] [options]"


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in ("env", "sac"):
        print(USAGE, file=sys.stderr)
        return 2
    if argv[0] == "env":
        from trifinger_mj.bench import env as bench
    else:
        from trifinger_mj.bench import sac as bench
    return bench.main(argv[1:]) or 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
