"""Updates/s of this checkout's SAC against the SAC of another git revision, side by side in one process.

    python tools/ab_agent.py REV [--threads 1] [--rounds 16] [--seconds 1] [--hidden 256,256] [--batch 256]

REV's ``trifinger_mj/agent`` package is copied out of git under another name and imported next to this
checkout's, both agents get the same batch size, networks and filled buffer, and they are timed in
alternating rounds (ABBA order), so that the ratio compares measurements seconds apart on a shared machine.
For changes to the agent only: the rest of the package is this checkout's.
"""

from __future__ import annotations

import argparse
import importlib
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import torch

from trifinger_mj.bench.sac import ACT_DIM, BUFFER_FILL, OBS_DIM, random_transitions, rate, sample_and_update

ROOT = Path(__file__).resolve().parents[1]
ALIAS = "trifinger_mj_at_rev"


def import_agent_at(rev: str, into: Path):
    """The ``trifinger_mj.agent`` package as it was at ``rev``, importable as ``ALIAS.agent``."""
    known = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--verify", "--quiet", f"{rev}^{{commit}}"],
                           capture_output=True, text=True)
    if known.returncode != 0:
        raise SystemExit(f"ab_agent: git knows no revision {rev!r} in {ROOT}")
    files = subprocess.run(
        ["git", "-C", str(ROOT), "ls-tree", "--name-only", rev, "trifinger_mj/agent/"],
        check=True, capture_output=True, text=True,
    ).stdout.split()
    package = into / ALIAS / "agent"
    package.mkdir(parents=True)
    (into / ALIAS / "__init__.py").write_text("")
    for path in files:
        if path.endswith(".py"):
            source = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{path}"],
                                    check=True, capture_output=True, text=True).stdout
            (package / Path(path).name).write_text(source.replace("trifinger_mj.agent", f"{ALIAS}.agent"))
    sys.path.insert(0, str(into))
    return importlib.import_module(f"{ALIAS}.agent")


def update_step(agent_module, hidden: tuple[int, ...], batch: int):
    torch.manual_seed(0)
    config = agent_module.SACConfig(hidden_sizes=hidden, batch_size=batch, device="cpu")
    return sample_and_update(agent_module.SAC(OBS_DIM, ACT_DIM, config), batch, random_transitions(BUFFER_FILL))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rev", help="git revision to compare against, e.g. HEAD~1")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--rounds", type=int, default=16)
    parser.add_argument("--seconds", type=float, default=1.0, help="length of one round per agent")
    parser.add_argument("--hidden", default="256,256")
    parser.add_argument("--batch", type=int, default=256)
    args = parser.parse_args(argv)
    hidden = tuple(int(h) for h in args.hidden.split(","))
    torch.set_num_threads(args.threads)

    import trifinger_mj.agent as this_agent

    old_rates, new_rates = [], []
    with tempfile.TemporaryDirectory() as tmp:
        old = update_step(import_agent_at(args.rev, Path(tmp)), hidden, args.batch)
        new = update_step(this_agent, hidden, args.batch)
        for r in range(args.rounds):
            pair = [(old, old_rates), (new, new_rates)]
            for step, rates in pair if r % 2 == 0 else reversed(pair):
                rates.append(rate(step, args.seconds))
    ratio = statistics.median(n / o for o, n in zip(old_rates, new_rates))
    print(f"{args.threads} thread(s), hidden {list(hidden)}, batch {args.batch}, {args.rounds} rounds of "
          f"{args.seconds} s: {args.rev} {statistics.median(old_rates):.1f} updates/s, this checkout "
          f"{statistics.median(new_rates):.1f}, ratio {ratio:.3f} (median of per-round ratios)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
