"""Where a training run's time goes: SAC updates, acting, simulation, replay, evaluation, logging, checkpoints.

    python -m trifinger_mj.bench train [--steps 20000] [--threads 1] [overrides ...]

Runs `trifinger_mj.train`'s loop on a composed config (default `+experiment=quickstart`, with its evaluation
and checkpoint rates scaled to the shorter run) and times each part with a wrapper around the functions that
do it. The first `agent.learning_starts` steps take uniform actions and no updates, a larger share of a
short run than of a long one; the default 20,000 steps keep that to 5 %. Each part's time is its own:
evaluation includes the acting and simulation it does, and nothing is counted twice. "other" is the loop
itself (bookkeeping, rolling statistics), the difference to the wall time.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterator, Sequence

from trifinger_mj import config as run_config, training
from trifinger_mj.agent import SAC, ReplayBuffer
from trifinger_mj.env import TriFingerEnv
from trifinger_mj.run_log import CsvLog, RunLog

# (owner, attribute, part). Evaluation is timed as a whole: the act and step calls inside it are its own.
PARTS = [
    *((owner, "__init__", "setup (once)") for owner in (TriFingerEnv, SAC, ReplayBuffer, RunLog)),
    (SAC, "update", "SAC update"),
    (ReplayBuffer, "sample", "replay sample"),
    (SAC, "act", "acting"),
    (TriFingerEnv, "step", "env step"),
    (TriFingerEnv, "reset", "env reset"),
    (ReplayBuffer, "add", "replay add"),
    (training, "run_episodes", "evaluation"),
    (training, "save", "checkpoints"),
    (RunLog, "scalars", "logging"),
    (RunLog, "progress", "logging"),
    (RunLog, "message", "logging"),
    (CsvLog, "write", "logging"),
]
INCLUSIVE = {"evaluation"}


class PartTimer:
    """Exclusive wall time per part: a part's nested timed calls count for the nested part, except inside
    an inclusive part, whose nested calls count for it."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self._nested: list[float] = []  # time spent in timed calls nested in each open call
        self._inside_inclusive = 0

    def wrap(self, function: Callable, part: str) -> Callable:
        @functools.wraps(function)
        def timed(*args, **kwargs):
            if self._inside_inclusive:
                return function(*args, **kwargs)
            self._nested.append(0.0)
            self._inside_inclusive += part in INCLUSIVE
            start = time.perf_counter()
            try:
                return function(*args, **kwargs)
            finally:
                elapsed = time.perf_counter() - start
                self._inside_inclusive -= part in INCLUSIVE
                self.seconds[part] += elapsed - self._nested.pop()
                self.calls[part] += 1
                if self._nested:
                    self._nested[-1] += elapsed

        return timed

    @contextlib.contextmanager
    def patched(self, parts: Sequence[tuple[object, str, str]]) -> Iterator[None]:
        """Each (owner, attribute, part) replaced by its timed wrapper for the duration of the block."""
        originals = [(owner, name, getattr(owner, name)) for owner, name, _ in parts]
        try:
            for (owner, name, part), (_, _, function) in zip(parts, originals):
                setattr(owner, name, self.wrap(function, part))
            yield
        finally:
            for owner, name, function in originals:
                setattr(owner, name, function)


def compose(overrides: Sequence[str]) -> run_config.TrainConfig:
    """The typed config `python -m trifinger_mj.train OVERRIDES` would run."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from omegaconf import OmegaConf

    from trifinger_mj.paths import data_dir

    with initialize_config_dir(config_dir=str(data_dir("conf")), version_base="1.3"):
        cfg = hydra_compose(config_name="config", overrides=list(overrides))
    return run_config.config_from_dict(OmegaConf.to_container(cfg, resolve=True))


def profile(config: run_config.TrainConfig) -> tuple[float, PartTimer]:
    """Train `config` in a temporary folder with every part timed; returns the wall time and the timer."""
    timer = PartTimer()
    with timer.patched(PARTS), tempfile.TemporaryDirectory() as run_dir:
        start = time.perf_counter()
        training.train(config, run_dir)
        wall = time.perf_counter() - start
    return wall, timer


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trifinger_mj.bench train", description=__doc__.splitlines()[0])
    parser.add_argument("overrides", nargs="*", default=["+experiment=quickstart"],
                        help="Hydra overrides, as for trifinger_mj.train (default: +experiment=quickstart)")
    parser.add_argument("--steps", type=int, default=20_000, help="env steps to train (default 20000)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = parser.parse_args(argv)
    if args.steps < 2000:
        parser.error(f"--steps must be at least 2000 (learning starts at 1000), got {args.steps}")
    config = compose(args.overrides)
    # The same evaluation and checkpoint work per env step as the full run, on the shorter run.
    scale = args.steps / config.total_steps
    # eval.every=0 evaluates once, at the end.
    evals = max(1, round(config.total_steps / config.eval.every)) if config.eval.every else 1
    eval_episodes = max(1, round(config.eval.episodes * evals * scale))
    config = dataclasses.replace(
        config, total_steps=args.steps, torch_threads=args.threads, quiet=True,
        checkpoint_every=args.steps, eval=dataclasses.replace(config.eval, every=0, episodes=eval_episodes))
    print(f"training {args.steps:,} env steps of {' '.join(args.overrides)} on {args.threads} thread(s); "
          f"one evaluation of {eval_episodes} episodes at the end (the full run's evaluation work per step)")
    wall, timer = profile(config)
    steps = config.total_steps
    print(f"\n{steps / wall:.0f} env steps/s; {1000 * wall / steps:.3f} ms per env step\n")
    print("| part | calls | ms per env step | share |")
    print("|---|---|---|---|")
    rows = sorted(timer.seconds.items(), key=lambda item: -item[1])
    rows.append(("other (the loop itself)", wall - sum(timer.seconds.values())))
    for part, seconds in rows:
        calls = timer.calls.get(part, "")
        print(f"| {part} | {calls} | {1000 * seconds / steps:.3f} | {100 * seconds / wall:.1f} % |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
