"""Training K runs in one process: their env steps in one EnvBatch, their SAC updates in one batched update
(agent/population.py). Each member is a `training.Run` in its own folder, with the same checkpoints, logs
and resume as a single run; the loop below differs from `training.train`'s only in that the members act,
step and learn together (and one that fails stops alone), and both call the same `training.learn`.
"""

from __future__ import annotations

import contextlib
import functools
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import torch

from trifinger_mj.agent import SAC
from trifinger_mj.agent.population import Population
from trifinger_mj.agent.replay import Batch
from trifinger_mj.config import TrainConfig
from trifinger_mj.env import EnvBatch, PhysicsError
from trifinger_mj.run_lock import RunLock
from trifinger_mj.run_files import last_good_checkpoint
from trifinger_mj.training import EXIT_CODE_PREEMPTED, Run, TrainingError, learn, stop_signals


def train_population(configs: Sequence[TrainConfig], run_dirs: Sequence[str | Path],
                     records: Sequence[Mapping[str, Any] | None] | None = None) -> list[dict[str, Any] | None]:
    """Train K runs in one process, their SAC updates batched (agent/population.py); one folder per run.

    Each run is what `train` would make of it (the same folder, checkpoints, logs and resume), except that
    the members learn in one batched update. They step in lockstep, so they must share the task's env
    settings (one episode length), batch size and update rate; they may differ in seed, curriculum,
    transfer and learning rate. A member that fails (non-finite loss, physics blow-up) stops with its last
    good checkpoint while the others go on. Returns each member's summary (None for a member that failed).
    """
    runs = [Run(c, d, r) for c, d, r in zip(configs, run_dirs, records or [None] * len(configs))]
    if len(runs) != len(configs) or len(set(r.run_dir.resolve() for r in runs)) != len(runs):
        raise ValueError("train_population needs one distinct run folder per config")
    check_lockstep(configs)
    summaries: list[dict[str, Any] | None] = [None] * len(runs)
    with contextlib.ExitStack() as held:
        for run in runs:
            held.enter_context(RunLock(run.run_dir))
        for run in runs:  # all before any: a misfit member must leave every folder as it was
            run.check_finished_settings()
        todo = []
        for k, run in enumerate(runs):
            summaries[k] = run.finished_summary()
            if summaries[k] is None:
                todo.append(run)
        if not todo:
            return summaries
        torch.set_num_threads(configs[0].torch_threads)
        try:
            for run in todo:
                run.start()
                run.log.console_prefix = f"seed={run.config.seed} "
            population = Population([run.agent for run in todo])
            for k, run in enumerate(todo):
                run.sync_agent = functools.partial(population.copy_member_to, k, run.agent)
            _population_loop(todo, population)
        finally:
            for run in todo:
                run.close()
    for k, run in enumerate(runs):
        if summaries[k] is None and run.stopped is None:
            summaries[k] = json.loads(run.summary_path.read_text())
    return summaries


def check_lockstep(configs: Sequence[TrainConfig]) -> None:
    first = configs[0]
    held = first.transfer.anchor_holds_temperature and bool(first.transfer.actor_anchor)

    def anchor_schedule(c: TrainConfig) -> tuple[float, int, float, int]:
        t = c.transfer
        return t.actor_anchor, t.anchor_steps, t.anchor_final, t.anchor_fade_steps

    for k, c in enumerate(configs):
        differs = [name for name, a, b in (("task", c.task, first.task),
                                           ("agent.batch_size", c.agent.batch_size, first.agent.batch_size),
                                           ("agent.updates_per_step", c.agent.updates_per_step,
                                            first.agent.updates_per_step),
                                           ("torch_threads", c.torch_threads, first.torch_threads),
                                           ("transfer.critic_warmup", c.transfer.critic_warmup,
                                            first.transfer.critic_warmup),
                                           ("transfer.critic_pretrain", c.transfer.critic_pretrain,
                                            first.transfer.critic_pretrain),
                                           ("transfer.actor_anchor", bool(c.transfer.actor_anchor),
                                            bool(first.transfer.actor_anchor)),
                                           ("transfer.anchor_holds_temperature", c.transfer.anchor_holds_temperature,
                                            first.transfer.anchor_holds_temperature),
                                           # a held temperature is one for all until every anchor lets go
                                           ("transfer.actor_anchor/anchor_steps/anchor_final/anchor_fade_steps",
                                            anchor_schedule(c) if held else None,
                                            anchor_schedule(first) if held else None)) if a != b]
        if differs:
            raise ValueError(f"population member {k} (seed={c.seed}) differs from member 0 in {differs}; members "
                             "step in lockstep and must share the task, batch size, update rate, threads, critic warm-up and "
                             "whether the actor is anchored (transfer.actor_anchor, anchor_holds_temperature; with "
                             "the temperature held, the anchor's whole schedule)")


def _empty_batch(members: int, agent: SAC, batch_size: int) -> Batch:
    """A batch with a leading member axis, filled in place by each member's replay buffer."""
    shapes = {"obs": (agent.obs_dim,), "actions": (agent.act_dim,), "rewards": (), "next_obs": (agent.obs_dim,),
              "dones": ()}
    return Batch(*(torch.empty(members, batch_size, *shapes[name], device=agent.device) for name in Batch._fields))


def _sample_all(runs: list[Run], batch: Batch) -> Batch:
    """Each member's batch into its row of `batch`, which it returns."""
    for k, run in enumerate(runs):
        if len(run.buffer):  # a member stopped on its first step has nothing to sample
            run.sampler.sample_into(batch, k)
    return batch


def _population_loop(runs: list[Run], population: Population) -> None:
    batch_size = runs[0].config.agent.batch_size
    batch = _empty_batch(len(runs), runs[0].agent, batch_size)
    envs = EnvBatch([run.env for run in runs])
    active = list(range(len(runs)))  # members still collecting; the others' updates are computed, unused
    preempted: list[int] = []

    def guarded(k: int, step: Callable[[], Any]) -> Any:
        """Run one member's step; a failure stops that member only, with its last good checkpoint."""
        try:
            return step()
        except (TrainingError, PhysicsError, ValueError) as err:  # ValueError: e.g. a diverged policy's NaN action
            runs[k].stopped = str(err)
            runs[k].log.message(f"member seed={runs[k].config.seed} stopped: {err}; "
                                f"{last_good_checkpoint(runs[k].run_dir)}; the other members go on")
            active.remove(k)
            return None

    def leave_if_done(k: int) -> None:
        if k in active and runs[k].done:
            guarded(k, runs[k].finish)
            if k in active:
                active.remove(k)

    for k in list(active):  # resumed at the end already (e.g. killed while finishing)
        leave_if_done(k)
    with stop_signals() as stop:
        while active:
            actions = population.act(np.stack([run.obs for run in runs]))
            for k in list(active):
                warmup = runs[k].warmup_action()
                if warmup is not None:
                    actions[k] = warmup
                guarded(k, lambda: runs[k].check_action(actions[k]))  # a diverged policy stops before it steps
            stepping = list(active)  # all envs in one EnvBatch step, each member's result stored as collect would
            ended = []
            for k, stepped in zip(stepping, envs.step(actions[stepping], stepping)):
                if guarded(k, lambda: runs[k].store(actions[k], stepped)):
                    ended.append(k)
            # In lockstep the members earn the same updates; one still refilling its buffer holds all back.
            if active and all(runs[k].ready_to_learn() for k in active):
                updates = min(runs[k].due_updates() for k in active)
                if updates:
                    learn(population, runs, active, updates, functools.partial(_sample_all, runs, batch))
            logging = [k for k in active if runs[k].log_due()]
            if logging:
                metrics = population.metrics()
                for k in logging:
                    guarded(k, lambda: runs[k].log_progress(metrics[k]))
            for k in ended:
                if k in active and guarded(k, lambda: runs[k].end_episode(stop)):
                    preempted.append(k)  # checkpointed at its episode's end
                    active.remove(k)
            for k in list(active):
                leave_if_done(k)
    if preempted:
        raise SystemExit(EXIT_CODE_PREEMPTED)
