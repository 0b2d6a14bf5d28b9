"""The training loop: SAC on a TriFinger task, with a curriculum, transfer, logging, evaluation and resume.

`train(config, run_dir)` trains one agent; population_training.train_population trains K of them in one
process with one batched update (agent/population.py). Both loops read top to bottom the same way: start or
resume, then per env step collect, `learn` (written once for both, on transfer's schedule, which
transfer.FineTuning owns), and at the end of each episode log, move the curriculum, evaluate and
checkpoint. A `Run` owns one seed's folder and everything in it; the loops only decide who acts and who
learns.

A run resumes by itself from `run_dir/checkpoints/latest.pt` (so a SLURM requeue that reruns the same
command continues), and a finished run given a larger `total_steps` goes on from where it ended. It
writes a checkpoint every `checkpoint_every` env steps and on SIGTERM or SIGINT, keeps the best-evaluated
agent in `checkpoints/best.pt`, and stops with a clear message on a non-finite loss or a physics blow-up,
keeping the last good checkpoint. Checkpoints are written between episodes, so a resumed run starts a fresh
episode with the environment's random stream where it was. One process at a time trains in a folder.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import shutil
import signal
import time
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np
import torch
import yaml

from trifinger_mj.agent import RESUME, SAC, ReplayBuffer, load, save
from trifinger_mj.agent.checkpoint import read_extra
from trifinger_mj.agent.population import Population
from trifinger_mj.agent.replay import Batch, MixedReplay
from trifinger_mj.config import TrainConfig, changed_settings, config_to_dict
from trifinger_mj.curriculum import Curriculum
from trifinger_mj.demonstrations import make_demonstrations
from trifinger_mj.env import PhysicsError, Step
from trifinger_mj.evaluation import GRASP_MEASURES, run_episodes, summarize
from trifinger_mj.provenance import launched_under, library_versions, utc_now
from trifinger_mj.run_lock import RunLock
from trifinger_mj.run_files import (REPLAY_ADVICE, UnreadableCheckpoint, check_logs, is_finished, read_replay,
                                    read_summary, stopped_by_rule)
from trifinger_mj.run_log import RunLog
from trifinger_mj.transfer import FineTuning, apply_transfer, load_source_replay

CONFIRM_SEED_OFFSET = 5_000  # stop_at's confirmation episodes: eval.seed + this on (the study's final ones: 20000)
RECENT_EPISODES = 20  # episodes in the console's and TensorBoard's rolling success rate
EXIT_CODE_PREEMPTED = 143  # 128 + SIGTERM: the scheduler may requeue the job


class TrainingError(RuntimeError):
    """Training cannot go on (non-finite loss, physics blow-up); the last good checkpoint is kept."""


class RunSettingsError(ValueError):
    """The run folder holds a run with other settings than those asked for; nothing was changed."""


@dataclass
class Progress:
    """Where a run stands; stored in every checkpoint (as "loop")."""

    env_steps: int = 0
    episodes: int = 0
    update_credit: float = 0.0
    warmup_until: int = 0  # no updates before this env step
    critic_warmup_until: int = 0  # critic-only updates before this env step (transfer.critic_warmup)
    critic_pretrain_left: int = 0  # critic-only updates still owed before the first regular one
    last_eval: int = 0
    last_checkpoint: int = 0
    wall_time: float = 0.0
    started_at: str | None = None  # when the run first started (UTC), kept through resumes
    launched_under: dict | None = None  # the study and registration it was first launched under, if any
    best_eval: float = -1.0
    best_eval_step: int = 0
    source_replay_rng: Any = None  # the offline buffer's (transfer source's or demos') sampler state, for resume
    stopped: dict | None = None  # why the run ended before total_steps (stop_at), else None


class Run:
    """One seed's training in one folder: its env, replay buffer, curriculum, logs and checkpoints.

    `agent` is the one-agent SAC that acts, is evaluated and is checkpointed. In a population the
    batched learner holds the live weights; `sync_agent` then copies this member's into `agent` first.
    """

    def __init__(self, config: TrainConfig, run_dir: str | Path, record: Mapping[str, Any] | None = None) -> None:
        self.config, self.run_dir, self.record = config, Path(run_dir), dict(record or {})
        self.checkpoints = self.run_dir / "checkpoints"
        self.latest, self.final, self.best = (self.checkpoints / name for name in ("latest.pt", "final.pt", "best.pt"))
        self.summary_path = self.run_dir / "summary.json"
        self.sync_agent: Callable[[], None] = lambda: None
        self.stopped: str | None = None  # why a population member stopped early
        self.extending = False  # a finished run asked for more steps: it becomes unfinished once it has resumed

    # --- start or resume -----------------------------------------------------------------------------

    def finished_summary(self) -> dict[str, Any] | None:
        """The summary of a run finished at `total_steps` or beyond, or None if there is training to do.

        A finished run asked for more steps is extended: once `start` has read everything it resumes from,
        its summary and final checkpoint go, and it resumes from its end.
        """
        if not (self.final.exists() and self.summary_path.exists()):
            return None
        self.check_finished_settings()
        summary = read_summary(self.summary_path)
        if is_finished(summary, self.config):
            if not self.config.quiet:
                asked = "" if summary["env_steps"] == self.config.total_steps else \
                    f" (asked for {self.config.total_steps:,})"
                why = f" by stop_at={self.config.stop_at}" if stopped_by_rule(summary, self.config) else ""
                print(f"{self.run_dir} already finished at {summary['env_steps']:,} env steps{why}{asked}; nothing to do")
            return summary
        self.extending = True
        return None

    def check_finished_settings(self) -> None:
        """A finished run in this folder must have been trained with these settings (runtime ones aside)."""
        if not self.final.exists():
            return
        changed = changed_settings(read_extra(self.final)["config"], config_to_dict(self.config))
        if changed:  # e.g. fine-tuning from another source into the same folder: not the run asked for
            raise RunSettingsError(f"{self.run_dir} holds a finished run with other settings ({', '.join(changed)}); "
                                   "train into another out_dir")

    def start(self) -> None:
        """Build env, agent and buffer, resume from `latest.pt` or start fresh (with transfer), then open the
        sampler and the logs."""
        self._build()
        if self.latest.exists():
            notes = self._resume()
            check_logs(self.run_dir)
            if self.extending:  # everything the resume needs was read: unfinished until the new total_steps
                self.summary_path.unlink()
                self.final.unlink()
        else:
            notes = self._start_fresh()
        resumed_from = self.progress.env_steps
        self._open_sampler()
        # Uniform warm-up actions only for a fresh agent: a transferred or resumed policy collects its own.
        self.policy_warmup = (self.transfer_info["mode"] != "none" and self.config.transfer.warmup_with_policy) \
            or resumed_from > 0
        self._open_log(resumed_from, notes)
        self.recent: deque[tuple[float, bool]] = deque(maxlen=RECENT_EPISODES)
        self.last_eval: dict[str, float] = {}
        self.episode_return, self.fractional_sum, self.episode_length = 0.0, 0.0, 0
        self.obs, _ = self.env.reset()
        self.started = time.monotonic() - self.progress.wall_time
        self._updates_at_log, self._time_at_log = self.agent.num_updates, time.monotonic()

    def _build(self) -> None:
        """The run's curriculum, envs, agent, replay buffer and progress at step 0, seeded."""
        config, cfg = self.config, self.config.agent
        self.run_dir.mkdir(parents=True, exist_ok=True)
        torch.manual_seed(config.seed)
        self.curriculum = Curriculum(config.curriculum, config.total_steps)
        self.env = config.task.make_env(self.curriculum.stage_name)
        self.target_stage = config.curriculum.stages[-1]
        self.eval_env = config.task.make_env(self.target_stage)
        self.agent = SAC.for_spaces(self.env.observation_space, self.env.action_space, cfg)
        self.buffer = ReplayBuffer(min(cfg.buffer_size, config.total_steps), self.agent.obs_dim, self.agent.act_dim,
                                   self.agent.device, cfg.timeout_as_terminal, seed=config.seed, n_step=cfg.n_step,
                                   gamma=cfg.gamma)
        self.progress = Progress(warmup_until=cfg.learning_starts)
        self.env.reset(seed=config.seed)
        # The warm-up actions' stream, apart from the env's (the same seed would give the same numbers).
        self.env.action_space.seed(int(np.random.SeedSequence([config.seed, 1]).generate_state(1)[0]))

    def _start_fresh(self) -> list[str]:
        """Load what the transfer takes, start its schedule and evaluate the agent zero-shot where asked."""
        config = self.config
        self.progress.started_at, self.progress.launched_under = utc_now(), launched_under()
        self.transfer_info = apply_transfer(self.agent, config.transfer)
        self.fine_tuning = FineTuning(config.transfer, self.progress)
        if self.transfer_info["mode"] != "none":
            self.fine_tuning.begin(config.agent.learning_starts)
        self.fine_tuning.hold_actor(self.agent)
        if config.transfer.zero_shot_episodes:  # the agent before any update: loaded, or a fresh one's
            self.transfer_info["zero_shot"] = self._evaluate_agent(config.transfer.zero_shot_episodes,
                                                                   config.eval.seed)
        # A fresh start: whatever an attempt killed before its first checkpoint logged is void.
        shutil.rmtree(self.run_dir / "tb", ignore_errors=True)
        return []

    def _open_sampler(self) -> None:
        """What updates sample: the run's buffer, or it beside an offline one (the transfer source's replay
        buffer, or scripted demonstrations, which are made again on resume: the same seed, the same episodes)."""
        config = self.config
        self.sampler: ReplayBuffer | MixedReplay = self.buffer
        self.offline_name, self.demo_scores = "", None  # what the sampler's offline buffer holds
        if self.transfer_info["mode"] != "none" and config.transfer.replay:
            self.offline_name = "the source's"
            self.sampler = MixedReplay(self.buffer, self._source_replay(), config.transfer.replay_fraction)
        elif config.demos.episodes:
            demo_env = config.task.make_env(self.curriculum.stage_name)
            demos, self.demo_scores = make_demonstrations(config.demos, demo_env, self.buffer, config.seed)
            self.offline_name = "the demonstrations'"
            self.sampler = MixedReplay(self.buffer, demos, config.demos.fraction)
            self.agent.set_cloning(self.sampler.offline_count(config.agent.batch_size), config.demos.clone_weight)
        if isinstance(self.sampler, MixedReplay) and self.progress.source_replay_rng is not None:
            self.sampler.offline.generator.set_state(self.progress.source_replay_rng)

    def _open_log(self, resumed_from: int, notes: list[str]) -> None:
        """The run's logs, config.yaml, and the start-up lines: the resume point, or the transfer's zero-shot
        level and the offline buffer."""
        config = self.config
        grasp_columns = [f"{m}_{stat}" for m in GRASP_MEASURES for stat in ("mean", "std")] \
            if config.task.env.get("task") == "grasp" else []
        self.log = RunLog(self.run_dir, config.total_steps, resume_step=resumed_from, quiet=config.quiet,
                          extra_eval_fields=grasp_columns)
        record = yaml.safe_dump(self.record or config_to_dict(config), sort_keys=False)
        (self.run_dir / "config.yaml").write_text(record)
        if resumed_from:
            self.log.message(f"resuming {self.run_dir} at env step {resumed_from:,} (stage {self.curriculum.stage_name})")
        else:
            self.log.text("config", "```\n" + record + "```")
            self.log.stage(0, self.curriculum.stage_name)
            if self.transfer_info["mode"] != "none":
                self.log.message(f"{self.transfer_info['mode']} transfer from {self.transfer_info['checkpoint']}")
        for note in notes:
            self.log.message(note)
        if "zero_shot" in self.transfer_info and not resumed_from:
            zero_shot = self.transfer_info["zero_shot"]
            self.log.evaluations.write({"env_step": 0, "stage": self.curriculum.stage, **zero_shot})
            self.log.message(f"  zero-shot on {self.target_stage}: fractional success "
                             f"{zero_shot['fractional_success_mean']:.3f}, success rate {zero_shot['success_mean']:.2f} "
                             f"({int(zero_shot['episodes'])} episodes before any update)")
        if self.demo_scores is not None and not resumed_from:
            scores = self.demo_scores
            grasped = f", grasp success {scores['grasp_success_mean']:.2f}" if "grasp_success_mean" in scores else ""
            self.log.message(f"  {scores['episodes']} scripted demonstrations: return {scores['return_mean']:.1f}{grasped}")
        if isinstance(self.sampler, MixedReplay):
            fraction = self.sampler.fraction
            share = "uniform over both" if fraction is None else f"{fraction:.0%} of every batch"
            self.log.message(f"  sampling {self.offline_name} {len(self.sampler.offline):,} transitions beside the new ({share})")

    def _source_replay(self) -> ReplayBuffer:
        """The transfer source's replay buffer, relabelled with this task's reward where the source's differs."""
        config = self.config
        checkpoint = Path(self.transfer_info["checkpoint"])
        source = read_extra(checkpoint)["config"]
        if source["agent"]["timeout_as_terminal"] != config.agent.timeout_as_terminal:
            raise ValueError(f"transfer.replay: the source {checkpoint} masked time-outs with timeout_as_terminal="
                             f"{source['agent']['timeout_as_terminal']}, this run with {config.agent.timeout_as_terminal}; "
                             "its stored transitions would bootstrap differently: set transfer.replay=false")
        same_reward = all(source["task"]["env"].get(k) == config.task.env.get(k) for k in ("task", "reward"))
        # Its rows may hold other n-step returns than this run's: each row's done carries its own discount.
        seed = int(np.random.SeedSequence([config.seed, 2]).generate_state(1)[0])
        return load_source_replay(checkpoint, self.agent.device, None if same_reward else self.env.rewards_of, seed)

    def _resume(self) -> list[str]:
        config, cfg = self.config, self.config.agent
        # Settings first: a changed network size would otherwise surface as a checkpoint shape error.
        changed = changed_settings(read_extra(self.latest)["config"], config_to_dict(config))
        if changed:
            raise RunSettingsError(f"{self.run_dir} holds a run with other settings ({', '.join(changed)}); "
                             "resume it with its own settings or train into another out_dir")
        extra = load(self.latest, self.agent, RESUME).extra
        self.progress = Progress(**extra["loop"])
        self.progress.stopped = None  # a stopped run resumed is one extended past its stop (finished_summary)
        self.curriculum.load_state_dict(extra["curriculum"])
        self.transfer_info = extra["transfer"]
        self.fine_tuning = FineTuning(config.transfer, self.progress)
        # Not in the checkpoint: the anchor is the source's actor, read again (a run without one has no source).
        self.fine_tuning.hold_actor(self.agent, resumed_from=self.transfer_info.get("checkpoint"))
        self.env.action_space.np_random.bit_generator.state = extra["rng"]["warmup"]
        self.env.set_distribution(config.task.stages[self.curriculum.stage_name])
        self.env.np_random.bit_generator.state = extra["rng"]["env"]
        replay_path = self.checkpoints / "replay.pt"
        if config.save_replay and replay_path.exists():
            replay = read_replay(replay_path)
            try:
                self.buffer.load_state_dict(replay)  # another capacity (total_steps changed) keeps the newest
            except ValueError as err:
                raise UnreadableCheckpoint(f"{replay_path} does not fit this run's replay buffer ({err}); "
                                           f"{REPLAY_ADVICE}") from None
            if replay["capacity"] != self.buffer.capacity:
                return [f"replay buffer of capacity {replay['capacity']:,} loaded into {self.buffer.capacity:,} "
                        f"slots ({len(self.buffer):,} transitions kept)"]
            return []
        # Refill before updating again, with the current policy.
        self.progress.warmup_until = self.progress.env_steps + cfg.learning_starts
        return [f"no saved replay buffer (save_replay={config.save_replay}): "
                f"{cfg.learning_starts:,} env steps of collection before updates resume"]

    # --- collect and update --------------------------------------------------------------------------

    @property
    def done(self) -> bool:
        return self.progress.env_steps >= self.config.total_steps or self.progress.stopped is not None

    def warmup_action(self) -> np.ndarray | None:
        """A uniform action from the env's action space during a fresh agent's warm-up, else None."""
        if self.progress.env_steps < self.progress.warmup_until and not self.policy_warmup:
            return self.env.action_space.sample()
        return None

    def collect(self, action: np.ndarray) -> bool:
        """One env step into the replay buffer; True when the episode ended."""
        self.check_action(action)
        try:
            stepped = self.env.step(action)
        except PhysicsError as err:
            stepped = err
        return self.store(action, stepped)

    def check_action(self, action: np.ndarray) -> None:
        if not np.isfinite(action).all():  # a diverged policy: its weights went non-finite in an update
            raise TrainingError(f"non-finite action at env step {self.progress.env_steps:,}: the policy diverged")

    def store(self, action: np.ndarray, stepped: Step | Exception) -> bool:
        """What env.step(action) returned, or the error it raised, into the replay buffer; True when the
        episode ended. `collect` after the stepping, which a population does for all members at once."""
        if isinstance(stepped, PhysicsError):
            raise TrainingError(f"physics blow-up at env step {self.progress.env_steps:,}: {stepped}") from stepped
        if isinstance(stepped, Exception):  # EnvBatch's refusal of an action
            raise stepped
        next_obs, reward, terminated, truncated, info = stepped
        self.buffer.add(self.obs, action, reward, next_obs, terminated, truncated)
        self.obs = next_obs
        self.progress.env_steps += 1
        self.episode_return += reward
        self.fractional_sum += info["fractional_success"]
        self.episode_length += 1
        self._last_info = info
        return terminated or truncated

    def ready_to_learn(self) -> bool:
        """Past the warm-up, with a batch's worth of transitions."""
        return self.progress.env_steps >= self.progress.warmup_until and len(self.buffer) >= self.config.agent.batch_size

    def take_critic_pretrain(self) -> int:
        """The critic-only updates owed before the first regular one (transfer.critic_pretrain), once."""
        owed = self.fine_tuning.take_pretrain()
        if owed:
            self.log.message(f"  {owed:,} critic-only updates on {len(self.sampler):,} transitions"
                             f"{' and ' + self.offline_name + ' buffer' if isinstance(self.sampler, MixedReplay) else ''} "
                             f"before the first update, at env step {self.progress.env_steps:,}")
        return owed

    def due_updates(self) -> int:
        """How many gradient updates this env step earns (SACConfig.updates_per_step); 0 in the warm-up."""
        if not self.ready_to_learn():
            return 0
        progress = self.progress
        progress.update_credit += self.config.agent.updates_per_step
        return int(progress.update_credit)

    def spend_updates(self, n: int) -> None:
        self.progress.update_credit -= n

    def learning_rate(self) -> float:
        return self.config.agent.learning_rate(self.progress.env_steps / self.config.total_steps)

    def log_due(self) -> bool:
        return self.progress.env_steps % self.config.log_every == 0

    def log_progress(self, metrics: Mapping[str, float]) -> None:
        """The console line and TensorBoard losses; a non-finite loss stops the run."""
        step = self.progress.env_steps
        bad = [k for k, v in metrics.items() if not math.isfinite(v)]
        if bad:
            raise TrainingError(f"non-finite {bad} at env step {step:,}: {dict(metrics)}")
        now = time.monotonic()
        updates = int(metrics.get("updates", self.agent.num_updates))
        updates_per_s = (updates - self._updates_at_log) / max(now - self._time_at_log, 1e-9)
        self._updates_at_log, self._time_at_log = updates, now
        returns = [r for r, _ in self.recent]
        stage = f"{self.curriculum.stage + 1}/{len(self.config.curriculum.stages)} {self.curriculum.stage_name}"
        rate = self.log.progress(step, stage, float(np.mean(returns)) if returns else float("nan"),
                                 float(np.mean([s for _, s in self.recent])) if self.recent else 0.0)
        self.log.scalars(step, {f"train/{k}": v for k, v in metrics.items()})
        self.log.scalars(step, {"time/steps_per_s": rate, "time/updates_per_s": updates_per_s,
                                "curriculum/stage": self.curriculum.stage})

    # --- the end of an episode -----------------------------------------------------------------------

    def end_episode(self, stop_signal: Sequence[int] = ()) -> bool:
        """Log the episode, move the curriculum, evaluate and checkpoint when due, then reset the env.

        On a stop signal it checkpoints instead of resetting and returns True: the caller then exits with
        EXIT_CODE_PREEMPTED.
        """
        progress, info = self.progress, self._last_info
        step = progress.env_steps
        progress.episodes += 1
        success = bool(info["success"])
        self.recent.append((self.episode_return, success))
        row = {"env_step": step, "episode": progress.episodes, "stage": self.curriculum.stage,
               "return": self.episode_return, "length": self.episode_length,
               "fractional_success": info["fractional_success"],
               "mean_fractional_success": self.fractional_sum / self.episode_length, "success": int(success),
               "wall_time": time.monotonic() - self.started}
        self.log.episodes.write(row)
        self.log.scalars(step, {"episode/return": self.episode_return, "episode/length": self.episode_length,
                                "episode/fractional_success": row["fractional_success"],
                                "episode/mean_fractional_success": row["mean_fractional_success"],
                                "episode/success_rate": float(np.mean([s for _, s in self.recent]))})
        self.episode_return, self.fractional_sum, self.episode_length = 0.0, 0.0, 0
        if self.curriculum.on_episode_end(step, success):
            self.env.set_distribution(self.config.task.stages[self.curriculum.stage_name])
            self.log.scalars(step, {"curriculum/stage": self.curriculum.stage})
            self.log.stage(step, self.curriculum.stage_name)
            self.log.message(f"  curriculum: stage {self.curriculum.stage_name} from env step {step:,}")
        if self.config.eval.every and step - progress.last_eval >= self.config.eval.every:
            self.stop_if_reached(self.evaluate())
        progress.wall_time = time.monotonic() - self.started
        if step - progress.last_checkpoint >= self.config.checkpoint_every or stop_signal:
            self.save_checkpoint(self.latest)
        if stop_signal:
            self.log.message(f"stopped by signal {stop_signal[0]} at env step {step:,}; checkpoint {self.latest}; "
                             "rerun the same command to resume")
            return True
        self.obs, _ = self.env.reset()
        return False

    def _evaluate_agent(self, episodes: int, seed: int) -> dict[str, float]:
        """The deterministic policy on `episodes` episodes of the target stage from `seed` on."""
        self.sync_agent()
        rows = run_episodes(lambda o: self.agent.act(o, deterministic=True), self.eval_env, episodes, seed,
                            self.config.eval.initial_joint_noise)
        return summarize(rows)

    def stop_if_reached(self, result: Mapping[str, float]) -> None:
        """stop_at: an evaluation at or above it (in stop_metric) is confirmed on stop_episodes held-out
        episodes; if the confirmation holds too, the run ends here and its final checkpoint is this agent."""
        config, step, metric = self.config, self.progress.env_steps, self.config.stop_metric
        if config.stop_at is None or result[metric] < config.stop_at:
            return
        seed = config.eval.seed + CONFIRM_SEED_OFFSET
        confirm = self._evaluate_agent(config.stop_episodes, seed)
        reached = confirm[metric] >= config.stop_at
        self.log.message(f"  stop_at={config.stop_at} ({metric}): confirmation at {step:,} on {config.stop_episodes} "
                         f"episodes (seeds from {seed}): {confirm[metric]:.3f}{'; stopping here' if reached else '; going on'}")
        if reached:
            self.progress.stopped = {"reason": f"{metric} >= stop_at={config.stop_at}", "env_step": step,
                                     "stop_at": config.stop_at, "metric": metric, "confirm_seed": seed,
                                     "confirm": dict(confirm)}

    def evaluate(self) -> dict[str, float]:
        """The deterministic policy on the target stage's evaluation episodes; keeps the best agent."""
        config, step = self.config, self.progress.env_steps
        result = self._evaluate_agent(config.eval.episodes, config.eval.seed)
        self.log.evaluations.write({"env_step": step, "stage": self.curriculum.stage, **result})
        self.log.scalars(step, {f"eval/{k}": v for k, v in result.items() if k != "episodes"})
        self.log.message(f"  eval at {step:,}: fractional success {result['fractional_success_mean']:.3f}"
                         f" +- {result['fractional_success_std']:.3f}, success rate {result['success_mean']:.2f},"
                         f" return {result['return_mean']:.1f} ({config.eval.episodes} episodes, {self.target_stage})")
        self.progress.last_eval = step
        # Deterministic evaluations swing between consecutive checkpoints; keep the best one for evaluate.
        if result["fractional_success_mean"] > self.progress.best_eval:
            self.progress.best_eval, self.progress.best_eval_step = result["fractional_success_mean"], step
            self.save_checkpoint(self.best, resume_point=False)
        self.last_eval = result
        return result

    def save_checkpoint(self, path: Path, resume_point: bool = True) -> None:
        self.sync_agent()
        if self.config.save_replay and resume_point:  # first, so that a checkpoint never points past its buffer
            tmp = self.checkpoints / "replay.pt.tmp"
            self.checkpoints.mkdir(parents=True, exist_ok=True)
            torch.save(self.buffer.state_dict(), tmp)
            tmp.replace(self.checkpoints / "replay.pt")
        progress = self.progress
        if resume_point:  # stored as it will be after this save: a resumed run then checkpoints on schedule
            progress.last_checkpoint = progress.env_steps
        if isinstance(self.sampler, MixedReplay):
            progress.source_replay_rng = self.sampler.offline.generator.get_state()
        save(path, self.agent, counters={"env_steps": progress.env_steps, "episodes": progress.episodes}, extra={
            "loop": dataclasses.asdict(progress), "curriculum": self.curriculum.state_dict(),
            "transfer": self.transfer_info,
            "rng": {"warmup": self.env.action_space.np_random.bit_generator.state,
                    "env": self.env.np_random.bit_generator.state},
            "config": config_to_dict(self.config), "record": self.record,
        })

    def finish(self) -> dict[str, Any]:
        """The final evaluation, checkpoints and summary.json."""
        progress = self.progress
        # The end of the last episode may just have been evaluated.
        final_eval = self.last_eval if self.last_eval and progress.last_eval == progress.env_steps else self.evaluate()
        progress.wall_time = time.monotonic() - self.started
        self.save_checkpoint(self.latest)
        self.save_checkpoint(self.final, resume_point=False)  # the same state: replay.pt is written once
        summary = {"env_steps": progress.env_steps, "episodes": progress.episodes, "updates": self.agent.num_updates,
                   "wall_time_s": progress.wall_time, "stage_switches": self.curriculum.switches,
                   "curriculum_stages": list(self.config.curriculum.stages),
                   "transfer": self.transfer_info, "demonstrations": self.demo_scores,
                   "final_eval": final_eval, "stopped": progress.stopped,
                   "best_eval": {"env_step": progress.best_eval_step, "fractional_success_mean": progress.best_eval},
                   "versions": library_versions(), "started_at": progress.started_at,
                   "launched_under": progress.launched_under}
        tmp = self.summary_path.with_suffix(".json.tmp")  # a kill mid-write must not leave half a summary
        tmp.write_text(json.dumps(summary, indent=2))
        tmp.replace(self.summary_path)
        self.log.final(progress.env_steps, self._hparams(), {f"final/{k}": v for k, v in final_eval.items() if k != "episodes"})
        self.log.message(f"finished {progress.env_steps:,} env steps in {progress.wall_time / 60:.1f} min: final "
                         f"evaluation {final_eval['fractional_success_mean']:.3f} fractional success, success rate "
                         f"{final_eval['success_mean']:.2f} ({self.config.eval.episodes} episodes); {self.run_dir}")
        return summary

    def _hparams(self) -> dict[str, Any]:
        config = self.config
        return {"task": config.task.name, "curriculum": config.curriculum.name, "transfer": config.transfer.mode,
                "agent.lr": config.agent.lr, "agent.lr_final": str(config.agent.lr_final),
                "agent.hidden_sizes": str(list(config.agent.hidden_sizes)), "agent.batch_size": config.agent.batch_size,
                "total_steps": config.total_steps, "seed": config.seed}

    def close(self) -> None:
        if hasattr(self, "log"):
            self.log.close()


@contextlib.contextmanager
def stop_signals() -> Iterator[list[int]]:
    """SIGTERM and SIGINT recorded in a list instead of stopping the process mid-step."""
    received: list[int] = []
    previous = {s: signal.signal(s, lambda signum, _: received.append(signum)) for s in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield received
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


class OneAgent:
    """A lone SAC in the shape of a Population (agent/population.py), so that `learn` serves both loops."""

    def __init__(self, agent: SAC) -> None:
        self.agent = agent

    @property
    def anchor(self) -> Any:
        return self.agent.anchor

    def set_learning_rates(self, rates: Sequence[float]) -> None:
        self.agent.set_learning_rate(rates[0])

    def set_actor_frozen(self, frozen: bool) -> None:
        self.agent.set_actor_frozen(frozen)

    def set_anchor_weights(self, weights: Sequence[float]) -> None:
        self.agent.set_anchor_weight(weights[0])

    def set_anchors(self, actors: Sequence[Any]) -> None:
        self.agent.set_anchor(actors[0])

    def update(self, batch: Batch) -> None:
        self.agent.update(batch)


def learn(learner: OneAgent | Population, runs: Sequence[Run], active: Sequence[int], updates: int,
          next_batch: Callable[[], Batch]) -> None:
    """The `updates` gradient updates this env step earned, on the learning-rate schedule and each run's
    fine-tuning schedule (transfer.FineTuning): first the critic-only updates still owed, then the actor
    frozen while any active run's critic warms up, the anchors at their weights (let go of, and no longer
    computed, once every active run's weight is 0), and the updates themselves. `next_batch` samples one
    batch (a population's: every member's at once); `active` are the runs still training."""
    if any(run.config.agent.lr_final is not None for run in runs):
        learner.set_learning_rates([run.learning_rate() for run in runs])
    # Members share the critic warm-up settings (population_training.check_lockstep), so they warm up together.
    owed = max([runs[k].take_critic_pretrain() for k in active])
    if owed:
        learner.set_actor_frozen(True)
        for _ in range(owed):
            learner.update(next_batch())
    learner.set_actor_frozen(any(runs[k].fine_tuning.actor_frozen() for k in active))
    if learner.anchor is not None:
        weights = [run.fine_tuning.anchor_weight() for run in runs]
        learner.set_anchor_weights(weights)
        if not any(weights[k] for k in active):  # let go (a stopped member's weight is frozen)
            learner.set_anchors([None] * len(runs))
    for _ in range(updates):
        learner.update(next_batch())
    for k in active:
        runs[k].spend_updates(updates)


def train(config: TrainConfig, run_dir: str | Path, record: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Train (or resume, extend, or report a finished run) in `run_dir`; returns the run's summary.

    The typed config is stored with the checkpoints (config_to_dict), and `record` beside it and in
    `config.yaml` (e.g. the composed Hydra config, as plain containers).
    """
    run = Run(config, run_dir, record)
    with RunLock(run.run_dir):
        summary = run.finished_summary()
        if summary is not None:
            return summary
        torch.set_num_threads(config.torch_threads)
        try:
            run.start()
            agent, batch_size = run.agent, config.agent.batch_size
            learner = OneAgent(agent)
            with stop_signals() as stop:
                while not run.done:
                    action = run.warmup_action()
                    episode_ended = run.collect(agent.act(run.obs) if action is None else action)
                    updates = run.due_updates()
                    if updates:
                        learn(learner, [run], [0], updates, lambda: run.sampler.sample(batch_size))
                    if run.log_due():
                        run.log_progress(agent.metrics())
                    if episode_ended and run.end_episode(stop):
                        raise SystemExit(EXIT_CODE_PREEMPTED)
                return run.finish()
        except TrainingError as err:
            run.log.message(f"training stopped: {err}", console=False)  # train.py says it on the console
            raise
        finally:
            run.close()
