"""A population's training speed: env steps/s per member for K members in one process against single runs.

    python -m trifinger_mj.bench population [--members 1,2,4,8] [--threads 1,2] [--agents cpu_fast,causalworld]
                                            [--steps 2000] [--rounds 2] [overrides ...]

For each agent preset and torch thread count, trains `--steps` env steps of the composed config (default
`+experiment=quickstart`, learning from env step 256 on, no evaluation but the final one) as one single run
and as populations of K members (`population_training.train_population`), alternating in rounds, all in
this process.
A population's rate is its members' env steps over its wall time (K x steps / seconds); the ratio is that
over the single run's rate, the best round of each. One core's worth of single runs is one run at a time,
so a ratio above 1 is what the population saves on a laptop's seed sweep.

A second table splits that ratio in two: the gradient update alone (one agent's against a population's per
member, timed on random batches, alternating in the same rounds) and everything else a member's env step
costs (the env, acting, the replay buffer, the loop: the run's wall time less its updates, per env step).
The whole ratio lies between the two, weighted by their shares of the time.

A third table (with two or more sizes K) fits each part's cost per member as shared / K + own: what the
members share (Python and dispatch, paid once per population step) and what each costs alone however many
there are (its arithmetic). `own` bounds the ratio: as K grows it tends to single / own, the most this
machine's population can give per member at these network sizes.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import torch

from trifinger_mj import population_training, training
from trifinger_mj.agent import SAC, SACConfig
from trifinger_mj.agent.population import Population
from trifinger_mj.agent.replay import Batch
from trifinger_mj.bench.train import compose
from trifinger_mj.config import TrainConfig

OBS_DIM, ACT_DIM = 56, 9  # the pushing tasks' observation and action (the update's cost depends on them only)


def bench_config(overrides: Sequence[str], agent: str, steps: int, threads: int) -> TrainConfig:
    config = compose([*overrides, f"agent={agent}"])
    return dataclasses.replace(
        config, total_steps=steps, torch_threads=threads, quiet=True, checkpoint_every=steps,
        agent=dataclasses.replace(config.agent, learning_starts=256, device="cpu"),
        eval=dataclasses.replace(config.eval, every=0, episodes=1))


def time_members(config: TrainConfig, members: int) -> float:
    """Wall seconds to train `members` seeds of `config`: one single run (members=0) or a population."""
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        if members == 0:
            training.train(config, Path(tmp) / "single")
        else:
            configs = [dataclasses.replace(config, seed=k) for k in range(members)]
            population_training.train_population(configs, [Path(tmp) / f"seed={k}" for k in range(members)])
        return time.perf_counter() - start


def update_seconds(config: SACConfig, members: int, updates: int, seed: int = 0) -> float:
    """Wall seconds per gradient update of one agent (members=0) or of a population of `members`, on random
    batches of the config's size (after 5 untimed updates)."""
    torch.manual_seed(seed)
    agents = [SAC(OBS_DIM, ACT_DIM, config) for _ in range(max(members, 1))]
    learner = agents[0] if members == 0 else Population(agents)
    rows = max(members, 1)
    shapes = ((OBS_DIM,), (ACT_DIM,), (), (OBS_DIM,), ())
    batch = Batch(*(torch.randn(rows, config.batch_size, *shape) for shape in shapes))
    batch = batch._replace(actions=batch.actions.clamp(-1, 1), dones=(batch.dones > 1.0).float())
    if members == 0:
        batch = Batch(*(t[0] for t in batch))
    for _ in range(5):
        learner.update(batch)
    start = time.perf_counter()
    for _ in range(updates):
        learner.update(batch)
    return (time.perf_counter() - start) / updates


def updates_in(config: TrainConfig) -> float:
    """The gradient updates one member makes in a run of `config` (from learning_starts on)."""
    return max(config.total_steps - config.agent.learning_starts, 0) * config.agent.updates_per_step


def shared_and_own(per_member: dict[int, float]) -> tuple[float, float]:
    """Least squares of per-member cost t(K) = shared / K + own over the measured sizes K (two or more)."""
    xs, ys = [1.0 / k for k in per_member], list(per_member.values())
    n, mean_x, mean_y = len(xs), sum(xs) / len(xs), sum(ys) / len(ys)
    spread = sum((x - mean_x) ** 2 for x in xs)
    if n < 2 or spread == 0:
        raise ValueError(f"the fit needs two or more population sizes, got {sorted(per_member)}")
    shared = sum((x - mean_x) * (y - mean_y) for x, y in zip(xs, ys)) / spread
    return shared, mean_y - shared * mean_x


def _ints(text: str) -> list[int]:
    values = [int(v) for v in text.split(",")]
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected positive integers separated by commas, got {text!r}")
    return values


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trifinger_mj.bench population",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("overrides", nargs="*", default=["+experiment=quickstart"],
                        help="Hydra overrides, as for trifinger_mj.train (default: +experiment=quickstart)")
    parser.add_argument("--members", type=_ints, default=[1, 2, 4, 8], help="population sizes (default 1,2,4,8)")
    parser.add_argument("--threads", type=_ints, default=[1, 2], help="torch thread counts (default 1,2)")
    parser.add_argument("--agents", default="cpu_fast,causalworld", help="agent presets (default cpu_fast,causalworld)")
    parser.add_argument("--steps", type=int, default=2000, help="env steps per member (default 2000; updates from 256)")
    parser.add_argument("--rounds", type=int, default=2, help="alternating rounds; the best counts (default 2)")
    args = parser.parse_args(argv)
    if args.steps < 512 or args.rounds < 1:
        parser.error(f"--steps must be at least 512 and --rounds at least 1; got {args.steps} and {args.rounds}")
    print(f"{args.steps:,} env steps per member of {' '.join(args.overrides)}; best of {args.rounds} rounds\n")
    print("| agent | threads | K | single run: env steps/s | population: env steps/s per member | ratio |")
    print("|---|---|---|---|---|---|")
    splits = []
    for agent in args.agents.split(","):
        for threads in args.threads:
            config = bench_config(args.overrides, agent, args.steps, threads)
            time_members(dataclasses.replace(config, total_steps=300), 1)  # untimed: first-use costs
            torch.set_num_threads(threads)
            best: dict[int, float] = {}
            best_update: dict[int, float] = {}
            for _ in range(args.rounds):
                for members in [0, *args.members]:
                    seconds = time_members(config, members)
                    best[members] = min(best.get(members, float("inf")), seconds)
                    update = update_seconds(config.agent, members, updates=100)
                    best_update[members] = min(best_update.get(members, float("inf")), update)
            single = args.steps / best[0]
            for members in args.members:
                per_member = members * args.steps / best[members]
                print(f"| {agent} | {threads} | {members} | {single:.0f} | {per_member:.0f} | {per_member / single:.2f}x |",
                      flush=True)
            splits.append((agent, threads, config, best, best_update))
    print("\nThe same ratio in two parts: the update alone, and the rest of a member's env step (the run's wall time "
          "less its updates)\n")
    print("| agent | threads | K | update: single ms | population ms per member | ratio | rest per env step: "
          "single ms | population ms per member | ratio |")
    print("|---|---|---|---|---|---|---|---|---|")
    fits = []
    for agent, threads, config, best, best_update in splits:
        updates = updates_in(config)
        rest_single = (best[0] - updates * best_update[0]) / args.steps
        update_costs, rest_costs = {}, {}
        for members in args.members:
            per_member_update = best_update[members] / members
            rest = (best[members] - updates * best_update[members]) / (members * args.steps)
            update_costs[members], rest_costs[members] = per_member_update, rest
            print(f"| {agent} | {threads} | {members} | {best_update[0] * 1e3:.2f} | {per_member_update * 1e3:.2f} | "
                  f"{best_update[0] / per_member_update:.2f}x | {rest_single * 1e3:.2f} | {rest * 1e3:.2f} | "
                  f"{rest_single / rest:.2f}x |", flush=True)
        fits.append((agent, threads, updates / args.steps, best_update[0], rest_single, update_costs, rest_costs))
    if len(args.members) < 2:
        return 0
    print("\nEach part's cost per member fitted as shared / K + own over the K above (ms), and the ratio it tends "
          "to as K grows: single / own, per env step (the update's share at the run's updates per env step)\n")
    print("| agent | threads | update: shared | own | ceiling | rest: shared | own | ceiling | env step ceiling |")
    print("|---|---|---|---|---|---|---|---|---|")
    for agent, threads, per_step, update_single, rest_single, update_costs, rest_costs in fits:
        (update_shared, update_own), (rest_shared, rest_own) = shared_and_own(update_costs), shared_and_own(rest_costs)
        whole = (per_step * update_single + rest_single) / (per_step * update_own + rest_own)
        print(f"| {agent} | {threads} | {update_shared * 1e3:.2f} | {update_own * 1e3:.2f} | "
              f"{update_single / update_own:.2f}x | {rest_shared * 1e3:.3f} | {rest_own * 1e3:.3f} | "
              f"{rest_single / rest_own:.2f}x | {whole:.2f}x |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
