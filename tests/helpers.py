"""What the tests share: tiny configs that train in seconds, the CLI's tiny overrides, and helpers that read a
run's logs, hold or watch a run folder's lock and processes, and compare learners update by update."""

from __future__ import annotations

import copy
import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from trifinger_mj.agent import SAC, SACConfig
from trifinger_mj.agent.population import Population
from trifinger_mj.agent.replay import Batch
from trifinger_mj.config import TaskConfig, TrainConfig, config_from_dict
from trifinger_mj.curriculum import STAGE_NAMES
from trifinger_mj.evaluation import EvalConfig
from trifinger_mj.paths import data_dir
from trifinger_mj.run_log import RunLog
from trifinger_mj.training import train


TINY_AGENT = SACConfig(hidden_sizes=(32, 32), batch_size=32, learning_starts=50, buffer_size=10_000, device="cpu")


def tiny_task(name="fixed", task="push", **env):
    stages = {s: "paper_fixed" for s in STAGE_NAMES}
    if name == "goal":
        stages.update(intermediate="goal_intermediate", advanced="goal_advanced")
    return TaskConfig(name, env={"task": task, "intervention_space": "paper", "episode_seconds": 1.0, **env},
                      stages=stages, ood="paper_fixed")


def tiny_config(task=None, **overrides) -> TrainConfig:
    values = dict(task=task or tiny_task(), agent=TINY_AGENT, eval=EvalConfig(every=0, episodes=2), total_steps=300,
                  checkpoint_every=100, log_every=50, quiet=True)
    values.update(overrides)
    return TrainConfig(**values)


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def interrupt_at(monkeypatch, step):
    """Send this process SIGTERM when the progress line for `step` is printed."""
    original = RunLog.progress

    def progress(self, current, *args):
        if current == step:
            os.kill(os.getpid(), signal.SIGTERM)
        return original(self, current, *args)

    monkeypatch.setattr(RunLog, "progress", progress)


def crash_at(monkeypatch, step, config, run_dir):
    """Train until the progress line for `step`, then crash as a killed process would (no checkpoint)."""
    original = RunLog.progress

    def crash(self, current, *args):
        if current == step:
            raise RuntimeError("killed")
        return original(self, current, *args)

    monkeypatch.setattr(RunLog, "progress", crash)
    with pytest.raises(RuntimeError, match="killed"):
        train(config, run_dir)
    monkeypatch.undo()


def tensorboard_steps(run_dir, tag):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir / "tb"))
    events.Reload()
    return [e.step for e in events.Scalars(tag)]


CONF = data_dir("conf")


TINY = ["total_steps=200", "task.env.episode_seconds=1.0", "agent.hidden_sizes=[32,32]", "agent.batch_size=32",
        "agent.learning_starts=50", "agent.buffer_size=1000", "agent.device=cpu", "eval.episodes=1", "eval.every=0",
        "log_every=50", "checkpoint_every=100"]


def composed(overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("config", overrides=overrides, return_hydra_config=True)
        # Resolve outside a Hydra run: the run-dir interpolations need hydra.runtime, not wanted here.
        cfg = OmegaConf.to_container(cfg, resolve=False)
    cfg.pop("hydra")
    return config_from_dict(OmegaConf.to_container(OmegaConf.create(cfg), resolve=True))


def run_cli(args, cwd, check=True):
    result = subprocess.run([sys.executable, "-m", "trifinger_mj.train", *args], cwd=cwd, capture_output=True,
                            text=True, timeout=300)
    if check:
        assert result.returncode == 0, result.stderr[-3000:]
    return result


def assert_config_error(result, message):
    """Exit status 2 and one line on stderr that names the value: no traceback, no Hydra report."""
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and message in lines[0], result.stderr[-2000:]
    assert lines[0].startswith("config error") and "Traceback" not in result.stderr


HOLD_LOCK = "import sys, time; from trifinger_mj.run_lock import RunLock\nwith RunLock(sys.argv[1]):\n" \
            "    print('locked', flush=True); time.sleep(60)"


def hold_lock(run_dir: Path) -> subprocess.Popen:
    holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(run_dir)], stdout=subprocess.PIPE, text=True)
    assert holder.stdout.readline().strip() == "locked"
    return holder


def tree(root: Path) -> dict[str, bytes | None]:
    """Every folder (None) and file (its bytes) under `root`."""
    return {str(p.relative_to(root)): None if p.is_dir() else p.read_bytes() for p in sorted(root.rglob("*"))}


def descendants(pid: int) -> list[int]:
    """The processes below `pid` now (children, theirs, ...), from /proc."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            children.setdefault(int(stat[stat.rindex(")") + 2:].split()[1]), []).append(int(entry))
    found, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.append(child)
            todo.append(child)
    return found


def alive(pid: int) -> bool:
    """Running (a zombie, dead but not yet reaped, is not)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rindex(")") + 2] != "Z"


def wait_until_gone(pids: list[int], seconds: float) -> list[int]:
    """Wait up to `seconds` for `pids` to end; SIGKILL and return those still alive then (the test's own)."""
    deadline = time.monotonic() + seconds
    while any(alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [p for p in pids if alive(p)]
    for p in left:
        os.kill(p, signal.SIGKILL)
    return left


def stacked(batches: list[Batch]) -> Batch:
    return Batch(*(torch.stack(parts) for parts in zip(*batches)))


def assert_members_update_as_alone(agents: list[SAC], make_batch, updates: int) -> tuple[Population, list[SAC]]:
    """A population of `agents` and copies of them alone, each given `updates` updates on the same batches
    (make_batch(n, k): member k's n-th); each member's networks must end as its copy's. The caller sets the
    policy noise to zero, so that both sides draw the same actions. Returns the population and the copies."""
    singles = [copy.deepcopy(a) for a in agents]
    population = Population(agents)
    for n in range(updates):
        batches = [make_batch(n, k) for k in range(len(agents))]
        for single, batch in zip(singles, batches):
            single.update(batch)
        population.update(stacked(batches))
    for k, single in enumerate(singles):
        member = copy.deepcopy(agents[k])
        population.copy_member_to(k, member)
        for part in ("actor", "critic", "critic_target"):
            for (name, a), b in zip(getattr(single, part).state_dict().items(), getattr(member, part).state_dict().values()):
                torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-6, msg=f"member {k} {part}.{name}")
    return population, singles


def update_alike(agents: list[SAC], batches: list) -> None:
    """The same updates, with the same noise, for each of `agents` (free, at weight 0, weighted); the
    first two must stay identical, bit for bit: a term at weight 0 changes nothing."""
    for agent in agents:
        torch.manual_seed(1)
        for b in batches:
            agent.update(b)
    for a, b in zip(agents[0].actor.parameters(), agents[1].actor.parameters()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def evaluate_return(agent: SAC, env: gym.Env, episodes: int = 5) -> float:
    """The deterministic policy's mean return over `episodes` episodes from seeds 1000 on."""
    returns = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=1000 + episode)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(agent.act(obs, deterministic=True))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    return float(np.mean(returns))
