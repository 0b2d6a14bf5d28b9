"""SAC gradient updates per second: this agent, Stable-Baselines3's SAC, and the machine's matmul ceiling.

    python -m trifinger_mj.bench sac [--threads 1,2] [--seconds 8] [--rounds 8] [--hidden 256,256] [--batch 256]
    python -m trifinger_mj.bench sac --profile [--threads 1,2] [--updates 200]

Both agents get the same networks, batch, thread count and a filled replay buffer, and every timed
update includes sampling its batch. The measurements alternate in short rounds and report medians,
because the machine is shared and a single long run would compare different loads. ``--profile`` shows
instead where this SAC's update spends its time, part by part and in matrix products.
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import os
import statistics
import time
from collections.abc import Callable, Sequence

import gymnasium as gym
import numpy as np
import torch

from trifinger_mj.agent import SAC, Actor, ReplayBuffer, SACConfig, TwinQ
from trifinger_mj.agent import sac as sac_module
from trifinger_mj.bench.train import PartTimer

OBS_DIM = 56  # the tri-finger pushing observation
ACT_DIM = 9
BUFFER_FILL = 20_000
WARMUP_UPDATES = 5
# What one update calls, (owner, attribute, part); the rest of SAC.update is OTHER_PART.
UPDATE_PARTS = [
    (ReplayBuffer, "sample", "sample the batch"),
    (Actor, "sample", "actor forward passes (2)"),
    (TwinQ, "forward", "critic forward passes (3: target, critic loss, actor loss)"),
    (torch.Tensor, "backward", "backward passes (2: critic loss; actor and temperature losses)"),
    (sac_module, "adam_step", "Adam steps (3)"),
    (sac_module, "polyak_update", "Polyak step"),
]
OTHER_PART = "other (TD target, losses, metrics)"
MATMUL_OPS = {"aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm", "aten::baddbmm_"}


def update_flop(obs_dim: int, act_dim: int, hidden: Sequence[int], batch: int) -> float:
    """Floating-point operations in the matrix products of one update of this SAC, counted layer by layer.

    Per sample and layer of in x out weights, a forward pass costs in*out multiply-adds; a backward pass
    as many again for the weight gradient (when the weights train) and for the input gradient (when the
    input needs one: not for a layer fed by the batch; for the critic's first layer in the actor loss,
    only its action rows).
    """
    actor = list(zip([obs_dim, *hidden], [*hidden, 2 * act_dim]))
    critic = list(zip([obs_dim + act_dim, *hidden], [*hidden, 1]))

    def macs(layers: list[tuple[int, int]], backward: bool = False, weights: bool = False, first_rows: int = 0) -> int:
        forward = sum(i * o for i, o in layers)
        if not backward:
            return forward
        input_grad = first_rows * layers[0][1] + sum(i * o for i, o in layers[1:])
        return forward + (forward if weights else 0) + input_grad

    total = (
        macs(actor)  # a' ~ pi(s'), no gradient
        + 2 * macs(critic)  # both target Q(s', a')
        + 2 * macs(critic, backward=True, weights=True)  # critic loss
        + macs(actor, backward=True, weights=True)  # actor loss, actor side
        + 2 * macs(critic, backward=True, first_rows=act_dim)  # actor loss, dQ/da through the critic
    )
    return 2.0 * total * batch


def matmul_gflops(size: int, seconds: float) -> float:
    """Throughput of one float32 [size x size] @ [size x size] product, repeated."""
    a, b = torch.randn(size, size), torch.randn(size, size)
    out = torch.empty(size, size)
    for _ in range(10):
        torch.mm(a, b, out=out)
    count, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        for _ in range(20):
            torch.mm(a, b, out=out)
        count += 20
    return 2.0 * size**3 * count / elapsed / 1e9


def rate(step: Callable[[], None], seconds: float) -> float:
    """Calls of ``step`` per second over about ``seconds``."""
    count, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < seconds:
        step()
        count += 1
    return count / elapsed


def random_transitions(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "obs": rng.standard_normal((n, OBS_DIM)).astype(np.float32),
        "actions": rng.uniform(-1, 1, (n, ACT_DIM)).astype(np.float32),
        "rewards": rng.standard_normal(n).astype(np.float32),
        "next_obs": rng.standard_normal((n, OBS_DIM)).astype(np.float32),
        "dones": np.zeros(n, dtype=np.float32),
    }


def ours(hidden: Sequence[int], batch: int, data: dict[str, np.ndarray]) -> Callable[[], None]:
    """One sample-and-update step of this SAC (learned temperature, like SB3's default)."""
    config = SACConfig(hidden_sizes=tuple(hidden), batch_size=batch, device="cpu")
    return sample_and_update(SAC(OBS_DIM, ACT_DIM, config), batch, data)


def sample_and_update(agent: SAC, batch: int, data: dict[str, np.ndarray]) -> Callable[[], None]:
    """A warmed-up step that samples ``batch`` transitions of ``data`` and updates ``agent`` on them."""
    buffer = ReplayBuffer(BUFFER_FILL, OBS_DIM, ACT_DIM, seed=0)
    dones = data["dones"].astype(bool)
    buffer.add(data["obs"], data["actions"], data["rewards"], data["next_obs"], dones, dones)

    def step() -> None:
        agent.update(buffer.sample(batch))

    for _ in range(WARMUP_UPDATES):
        step()
    return step


def profile_update(hidden: Sequence[int], batch: int, data: dict[str, np.ndarray], updates: int) -> None:
    """Print each part's exclusive share of an update, then the matrix products' share under torch.profiler."""
    step = ours(hidden, batch, data)
    timer = PartTimer()
    with timer.patched(UPDATE_PARTS):
        start = time.perf_counter()
        for _ in range(updates):
            step()
        total = time.perf_counter() - start
    print("| part | ms per update | share |\n|---|---|---|")
    for part, seconds in [*timer.seconds.items(), (OTHER_PART, total - sum(timer.seconds.values()))]:
        print(f"| {part} | {1e3 * seconds / updates:.2f} | {100 * seconds / total:.0f} % |")
    print(f"| **update** | **{1e3 * total / updates:.2f}** | |")

    profiled = max(updates // 5, 5)
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        for _ in range(profiled):
            step()
    events = prof.key_averages()
    matmul_us = sum(e.self_cpu_time_total for e in events if e.key in MATMUL_OPS)
    all_us = sum(e.self_cpu_time_total for e in events)
    gflops = update_flop(OBS_DIM, ACT_DIM, hidden, batch) * profiled / (matmul_us * 1e-6) / 1e9
    ceiling = matmul_gflops(max(max(hidden), batch), 1.0)
    matmul_ms = 1e-3 * matmul_us / profiled
    update_ms = 1e3 * total / updates
    print(f"\ntorch.profiler, {profiled} updates: matrix products take {matmul_ms:.2f} ms per update, at "
          f"{gflops:.1f} GFLOP/s ({100 * gflops / ceiling:.0f} % of the {ceiling:.1f} GFLOP/s ceiling measured "
          f"right after): {100 * matmul_ms / update_ms:.0f} % of the unprofiled update above, and "
          f"{100 * matmul_us / all_us:.0f} % of the profiled CPU time (the profiler's own cost per operation "
          f"inflates the rest). Everything else: {update_ms - matmul_ms:.2f} ms per update")


def stable_baselines3(hidden: Sequence[int], batch: int, data: dict[str, np.ndarray]) -> Callable[[], None]:
    """One sample-and-update step of SB3's SAC with the same networks (SB3 is the `bench` extra)."""
    from stable_baselines3 import SAC as SB3SAC
    from stable_baselines3.common.logger import Logger

    class Spaces(gym.Env):  # SB3 reads the spaces only; nothing steps this env
        observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (ACT_DIM,), np.float32)

    model = SB3SAC(
        "MlpPolicy",
        Spaces(),
        buffer_size=BUFFER_FILL,
        learning_starts=0,
        batch_size=batch,
        policy_kwargs={"net_arch": list(hidden)},
        device="cpu",
        seed=0,
    )
    model.set_logger(Logger(folder=None, output_formats=[]))
    for i in range(BUFFER_FILL):
        model.replay_buffer.add(
            data["obs"][i : i + 1],
            data["next_obs"][i : i + 1],
            data["actions"][i : i + 1],
            data["rewards"][i : i + 1],
            data["dones"][i : i + 1],
            [{}],
        )

    def step() -> None:
        model.train(gradient_steps=1, batch_size=batch)

    for _ in range(WARMUP_UPDATES):
        step()
    return step


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trifinger_mj.bench sac", description=__doc__.splitlines()[0])
    parser.add_argument("--threads", default="1,2", help="torch thread counts to measure, comma-separated")
    parser.add_argument("--seconds", type=float, default=8.0, help="time per agent and thread count, split into rounds")
    parser.add_argument("--rounds", type=int, default=8, help="alternating rounds the time is split into")
    parser.add_argument("--hidden", default="256,256", help="hidden layer widths of actor and critics")
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--no-sb3", action="store_true", help="measure this SAC only")
    parser.add_argument("--profile", action="store_true", help="where this SAC's update spends its time")
    parser.add_argument("--updates", type=int, default=200, help="updates timed by --profile")
    args = parser.parse_args(argv)
    for name, value in (("--updates", args.updates), ("--rounds", args.rounds), ("--seconds", args.seconds)):
        if value <= 0:
            parser.error(f"{name} {value}: must be positive")
    threads = [int(t) for t in args.threads.split(",")]
    hidden = [int(h) for h in args.hidden.split(",")]
    slot = args.seconds / args.rounds

    torch.manual_seed(0)
    data = random_transitions(BUFFER_FILL)
    if args.profile:
        for n in threads:
            torch.set_num_threads(n)
            print(f"\nOne update of this SAC, {n} thread(s): obs {OBS_DIM}, act {ACT_DIM}, hidden {hidden}, "
                  f"batch {args.batch}, learned temperature; {args.updates} updates, exclusive time per part\n")
            profile_update(hidden, args.batch, data, args.updates)
        return 0
    flop = update_flop(OBS_DIM, ACT_DIM, hidden, args.batch)
    ceiling_size = max(max(hidden), args.batch)
    print(
        f"SAC updates/s: obs {OBS_DIM}, act {ACT_DIM}, hidden {hidden}, batch {args.batch}, learned temperature, "
        f"batch sampling included; torch {torch.__version__}; load average {os.getloadavg()[0]:.2f} at start"
    )
    print(
        f"{args.rounds} rounds of {slot:.1f} s per agent, in alternating order; ratio and share are per-round "
        f"medians. Ceiling: float32 {ceiling_size}^3 matmul. Update: {flop / 1e9:.3f} GFLOP of matmuls"
    )

    with_sb3 = not args.no_sb3 and importlib.util.find_spec("stable_baselines3") is not None
    if not args.no_sb3 and not with_sb3:
        print("stable-baselines3 is not installed (`pip install -e .[bench]` adds it); its column is skipped")

    table = []
    for n in threads:
        torch.set_num_threads(n)
        measure = {"matmul": lambda: matmul_gflops(ceiling_size, min(slot, 1.0)),
                   "ours": functools.partial(rate, ours(hidden, args.batch, data), slot)}
        if with_sb3:
            measure["sb3"] = functools.partial(rate, stable_baselines3(hidden, args.batch, data), slot)
        torch.set_num_threads(n)  # in case a library changed it while building
        rounds = []
        for r in range(args.rounds):
            order = list(measure) if r % 2 == 0 else list(reversed(measure))  # drift cancels out
            rounds.append({name: measure[name]() for name in order})
        table.append((n, rounds))

    print()
    print("| threads | matmul GFLOP/s | this SAC updates/s | SB3 updates/s | this SAC / SB3 "
          "| share of matmul ceiling |")
    print("|---|---|---|---|---|---|")
    for n, rounds in table:
        m = medians(rounds, flop)
        sb3, ratio = (f"{m['sb3']:.1f}", f"{m['ratio']:.2f}x") if "sb3" in m else ("-", "-")
        print(f"| {n} | {m['matmul']:.1f} | {m['ours']:.1f} | {sb3} | {ratio} | {100 * m['share']:.0f} % |")
    return 0


def medians(rounds: list[dict[str, float]], flop: float) -> dict[str, float]:
    """Medians over rounds; the ratio and the share are taken per round first, so that each compares
    measurements made seconds apart."""
    per_round = [
        {**r, "share": r["ours"] * flop / 1e9 / r["matmul"], **({"ratio": r["ours"] / r["sb3"]} if "sb3" in r else {})}
        for r in rounds
    ]
    return {key: statistics.median(r[key] for r in per_round) for key in per_round[0]}


if __name__ == "__main__":
    raise SystemExit(main())
