"""The training loop: SAC on a TriFinger task, with a curriculum, transfer, logging, evaluation and resume.

`train(config, run_dir)` is all there is. It resumes by itself from `run_dir/checkpoints/latest.pt` (so a
SLURM requeue that reruns the same command continues), writes a checkpoint every `checkpoint_every` env
steps and on SIGTERM or SIGINT, keeps the best-evaluated agent in `checkpoints/best.pt`, and stops with a
clear message on a non-finite loss or a physics blow-up, keeping the last good checkpoint. Checkpoints are
written between episodes, so a resumed run starts a fresh episode with the environment's random stream
where it was.
"""

from __future__ import annotations

import json
import math
import signal
import time
from collections import deque
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch

from trifinger_mj.agent import RESUME, SAC, ReplayBuffer, load, save
from trifinger_mj.agent.checkpoint import read_extra
from trifinger_mj.config import TrainConfig, changed_settings, config_to_dict
from trifinger_mj.curriculum import Curriculum
from trifinger_mj.env import PhysicsError
from trifinger_mj.evaluation import run_episodes, summarize
from trifinger_mj.run_log import RunLog
from trifinger_mj.transfer import apply_transfer

RECENT_EPISODES = 20  # episodes in the console's and TensorBoard's rolling success rate
EXIT_CODE_PREEMPTED = 143  # 128 + SIGTERM: the scheduler may requeue the job


class TrainingError(RuntimeError):
    """Training cannot go on (non-finite loss, physics blow-up); the last good checkpoint is kept."""


def train(config: TrainConfig, run_dir: str | Path, record: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Train (or resume, or report a finished run) in `run_dir`; returns the run's summary.

    The typed config is stored with the checkpoints (config_to_dict), and `record` beside it (e.g. the
    composed Hydra config, as plain containers).
    """
    run_dir = Path(run_dir)
    checkpoints = run_dir / "checkpoints"
    latest, final, best = checkpoints / "latest.pt", checkpoints / "final.pt", checkpoints / "best.pt"
    summary_path = run_dir / "summary.json"
    if final.exists() and summary_path.exists():
        changed = changed_settings(read_extra(final)["config"], config_to_dict(config))
        if changed:  # e.g. fine-tuning from another source into the same folder: not the run asked for
            raise ValueError(f"{run_dir} holds a finished run with other settings ({', '.join(changed)}); "
                             "train into another out_dir")
        summary = json.loads(summary_path.read_text())
        if not config.quiet:
            print(f"{run_dir} already finished at {summary['env_steps']:,} env steps; nothing to do")
        return summary
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(config.torch_threads)
    torch.manual_seed(config.seed)

    curriculum = Curriculum(config.curriculum, config.total_steps)
    env = config.task.make_env(curriculum.stage_name)
    target_stage = config.curriculum.stages[-1]
    eval_env = config.task.make_env(target_stage)
    agent = SAC.for_spaces(env.observation_space, env.action_space, config.agent)
    cfg = config.agent
    buffer = ReplayBuffer(min(cfg.buffer_size, config.total_steps), agent.obs_dim, agent.act_dim, agent.device,
                          cfg.timeout_as_terminal, seed=config.seed)
    warmup_rng = np.random.default_rng(config.seed)
    loop = {"env_steps": 0, "episodes": 0, "update_credit": 0.0, "warmup_until": cfg.learning_starts,
            "last_eval": 0, "last_checkpoint": 0, "wall_time": 0.0,
            "best_eval": -1.0, "best_eval_step": 0}
    env.reset(seed=config.seed)

    replay_note = None
    if latest.exists():
        # Settings first: a changed network size would otherwise surface as a checkpoint shape error.
        changed = changed_settings(read_extra(latest)["config"], config_to_dict(config))
        if changed:
            raise ValueError(f"{run_dir} holds a run with other settings ({', '.join(changed)}); "
                             "resume it with its own settings or train into another out_dir")
        extra = load(latest, agent, RESUME).extra
        loop.update(extra["loop"])
        curriculum.load_state_dict(extra["curriculum"])
        transfer_info = extra["transfer"]
        warmup_rng.bit_generator.state = extra["rng"]["warmup"]
        env.set_distribution(config.task.stages[curriculum.stage_name])
        env.np_random.bit_generator.state = extra["rng"]["env"]
        replay_path = checkpoints / "replay.pt"
        if config.save_replay and replay_path.exists():
            replay = torch.load(replay_path, weights_only=True)
            buffer.load_state_dict(replay)  # another capacity (total_steps changed) keeps the newest
            if replay["capacity"] != buffer.capacity:
                replay_note = (f"replay buffer of capacity {replay['capacity']:,} loaded into {buffer.capacity:,} "
                               f"slots ({len(buffer):,} transitions kept)")
        else:  # refill before updating again, with the current policy
            loop["warmup_until"] = loop["env_steps"] + cfg.learning_starts
            replay_note = (f"no saved replay buffer (save_replay={config.save_replay}): "
                           f"{cfg.learning_starts:,} env steps of collection before updates resume")
        resumed_from = loop["env_steps"]
    else:
        transfer_info = apply_transfer(agent, config.transfer)
        resumed_from = 0
    # Uniform warm-up actions only for a fresh agent: a transferred or resumed policy collects its own.
    policy_warmup = (transfer_info["mode"] != "none" and config.transfer.warmup_with_policy) or resumed_from > 0

    log = RunLog(run_dir, config.total_steps, resume_step=resumed_from, quiet=config.quiet)
    if resumed_from:
        log.message(f"resuming {run_dir} at env step {resumed_from:,} (stage {curriculum.stage_name})")
        if replay_note:
            log.message(replay_note)
    elif transfer_info["mode"] != "none":
        log.message(f"{transfer_info['mode']} transfer from {transfer_info['checkpoint']}")
    stop_signal: list[int] = []
    previous_handlers = {s: signal.signal(s, lambda signum, _: stop_signal.append(signum))
                         for s in (signal.SIGTERM, signal.SIGINT)}

    def save_checkpoint(path: Path, resume_point: bool = True) -> None:
        if config.save_replay and resume_point:  # first, so that a checkpoint never points past its buffer
            tmp = checkpoints / "replay.pt.tmp"
            checkpoints.mkdir(parents=True, exist_ok=True)
            torch.save(buffer.state_dict(), tmp)
            tmp.replace(checkpoints / "replay.pt")
        save(path, agent, counters={"env_steps": loop["env_steps"], "episodes": loop["episodes"]}, extra={
            "loop": dict(loop), "curriculum": curriculum.state_dict(), "transfer": transfer_info,
            "rng": {"warmup": warmup_rng.bit_generator.state, "env": env.np_random.bit_generator.state},
            "config": config_to_dict(config), "record": dict(record or {}),
        })
        if resume_point:
            loop["last_checkpoint"] = loop["env_steps"]

    last_eval: dict[str, float] = {}

    def evaluate() -> dict[str, float]:
        rows = run_episodes(lambda o: agent.act(o, deterministic=True), eval_env, config.eval.episodes,
                            config.eval.seed, config.eval.initial_joint_noise)
        result = summarize(rows)
        log.evaluations.write({"env_step": loop["env_steps"], "stage": curriculum.stage, **result})
        log.scalars(loop["env_steps"], {f"eval/{k}": v for k, v in result.items() if k != "episodes"})
        log.message(f"  eval at {loop['env_steps']:,}: fractional success {result['fractional_success_mean']:.3f}"
                    f" +- {result['fractional_success_std']:.3f}, success rate {result['success_mean']:.2f},"
                    f" return {result['return_mean']:.1f} ({config.eval.episodes} episodes, {target_stage})")
        loop["last_eval"] = loop["env_steps"]
        # Deterministic evaluations swing between consecutive checkpoints; keep the best one for evaluate.
        if result["fractional_success_mean"] > loop["best_eval"]:
            loop["best_eval"], loop["best_eval_step"] = result["fractional_success_mean"], loop["env_steps"]
            save_checkpoint(best, resume_point=False)
        last_eval.clear()
        last_eval.update(result)
        return result

    recent = deque(maxlen=RECENT_EPISODES)
    episode_return, fractional_sum, episode_length = 0.0, 0.0, 0
    obs, _ = env.reset()
    started = time.monotonic() - loop["wall_time"]
    updates_at_log, time_at_log = agent.num_updates, time.monotonic()
    try:
        while loop["env_steps"] < config.total_steps:
            if loop["env_steps"] < loop["warmup_until"] and not policy_warmup:
                action = warmup_rng.uniform(-1.0, 1.0, agent.act_dim).astype(np.float32)
            else:
                action = agent.act(obs)
            try:
                next_obs, reward, terminated, truncated, info = env.step(action)
            except PhysicsError as err:
                raise TrainingError(f"physics blow-up at env step {loop['env_steps']:,}: {err}") from err
            buffer.add(obs, action, reward, next_obs, terminated, truncated)
            obs = next_obs
            loop["env_steps"] += 1
            step = loop["env_steps"]
            episode_return += reward
            fractional_sum += info["fractional_success"]
            episode_length += 1

            if step >= loop["warmup_until"] and len(buffer) >= cfg.batch_size:
                loop["update_credit"] += cfg.updates_per_step
                if cfg.lr_final is not None:
                    agent.set_learning_rate(cfg.learning_rate(step / config.total_steps))
                while loop["update_credit"] >= 1.0:
                    agent.update(buffer.sample(cfg.batch_size))
                    loop["update_credit"] -= 1.0

            if step % config.log_every == 0:
                metrics = agent.metrics()
                bad = [k for k, v in metrics.items() if not math.isfinite(v)]
                if bad:
                    raise TrainingError(f"non-finite {bad} at env step {step:,}: {metrics}")
                now = time.monotonic()
                updates_per_s = (agent.num_updates - updates_at_log) / max(now - time_at_log, 1e-9)
                updates_at_log, time_at_log = agent.num_updates, now
                returns = [r for r, _ in recent]
                rate = log.progress(step, f"{curriculum.stage + 1}/{len(config.curriculum.stages)} "
                                          f"{curriculum.stage_name}",
                                    float(np.mean(returns)) if returns else float("nan"),
                                    float(np.mean([s for _, s in recent])) if recent else 0.0)
                log.scalars(step, {f"train/{k}": v for k, v in metrics.items()})
                log.scalars(step, {"time/steps_per_s": rate, "time/updates_per_s": updates_per_s,
                                   "curriculum/stage": curriculum.stage})

            if terminated or truncated:
                loop["episodes"] += 1
                success = bool(info["success"])
                recent.append((episode_return, success))
                row = {"env_step": step, "episode": loop["episodes"], "stage": curriculum.stage,
                       "return": episode_return, "length": episode_length,
                       "fractional_success": info["fractional_success"],
                       "mean_fractional_success": fractional_sum / episode_length, "success": int(success),
                       "wall_time": time.monotonic() - started}
                log.episodes.write(row)
                log.scalars(step, {"episode/return": episode_return, "episode/length": episode_length,
                                   "episode/fractional_success": row["fractional_success"],
                                   "episode/mean_fractional_success": row["mean_fractional_success"],
                                   "episode/success_rate": float(np.mean([s for _, s in recent]))})
                episode_return, fractional_sum, episode_length = 0.0, 0.0, 0
                if curriculum.on_episode_end(step, success):
                    env.set_distribution(config.task.stages[curriculum.stage_name])
                    log.scalars(step, {"curriculum/stage": curriculum.stage})
                    log.message(f"  curriculum: stage {curriculum.stage_name} from env step {step:,}")
                if config.eval.every and step - loop["last_eval"] >= config.eval.every:
                    evaluate()
                loop["wall_time"] = time.monotonic() - started
                if step - loop["last_checkpoint"] >= config.checkpoint_every or stop_signal:
                    save_checkpoint(latest)
                if stop_signal:
                    log.message(f"stopped by signal {stop_signal[0]} at env step {step:,}; checkpoint {latest}; "
                                "rerun the same command to resume")
                    raise SystemExit(EXIT_CODE_PREEMPTED)
                obs, _ = env.reset()

        # The end of the last episode may just have been evaluated.
        final_eval = dict(last_eval) if last_eval and loop["last_eval"] == loop["env_steps"] else evaluate()
        loop["wall_time"] = time.monotonic() - started
        save_checkpoint(latest)
        save_checkpoint(final)
        summary = {"env_steps": loop["env_steps"], "episodes": loop["episodes"], "updates": agent.num_updates,
                   "wall_time_s": loop["wall_time"], "stage_switches": curriculum.switches,
                   "curriculum_stages": list(config.curriculum.stages),
                   "transfer": transfer_info, "final_eval": final_eval,
                   "best_eval": {"env_step": loop["best_eval_step"], "fractional_success_mean": loop["best_eval"]}}
        summary_path.write_text(json.dumps(summary, indent=2))
        log.message(f"finished {loop['env_steps']:,} env steps in {loop['wall_time'] / 60:.1f} min; {run_dir}")
        return summary
    finally:
        log.close()
        for s, handler in previous_handlers.items():
            signal.signal(s, handler)
