"""python -m trifinger_mj.evaluate RUN_DIR_OR_CHECKPOINT [--episodes 100] [--splits in,ood,protocols] [--video 2]
    [--trace] [--sensitivity 0.0001,0.001,0.01]

The deterministic policy of a run, on fixed evaluation seeds shared by every method, for:
- `in`: the task's training distribution (the last curriculum stage, e.g. Table 1's advanced task);
- `ood`: the task's out-of-distribution range (assets/spaces.yaml: size_ood, goal_ood, mass_ood);
- `P0` ... `P11`: CausalWorld's pushing protocols adapted to our variables (`protocols` for all twelve).
Per split: mean and standard deviation of the last-step fractional success, of its mean over the episode,
and the success rate. Writes results.json, results.csv and per_episode.csv to RUN_DIR/eval/ (the run's final
or latest checkpoint, which analyze reads), RUN_DIR/eval_<name>/ for any other checkpoint such as
checkpoints/best.pt, or --out. Also written there on request:
- --video N: N in-distribution episodes as GIFs;
- --trace: one row per step in trace.csv, its plot trace.png, and when each episode's outcome settled;
- --sensitivity SCALES: sensitivity.csv, how widely start poses perturbed by each scale spread the outcome,
  closed loop and with the rest-pose episode's actions replayed open loop.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np
import torch

from trifinger_mj import interventions as iv
from trifinger_mj.agent import SAC
from trifinger_mj.agent.checkpoint import load, read_extra
from trifinger_mj.analyze import plot_trace
from trifinger_mj.env import TriFingerEnv
from trifinger_mj.evaluation import episodes_of, run_episodes, settle_times, start_sensitivity, summarize
from trifinger_mj.config import TrainConfig, config_from_dict
from trifinger_mj.transfer import CHECKPOINT_NAMES, resolve_source

SPLIT_FIELDS = ("split", "episodes", "fractional_success_mean", "fractional_success_std",
                "mean_fractional_success_mean", "mean_fractional_success_std", "success_mean", "success_std",
                "return_mean", "return_std", "iou_mean", "iou_std")


def split_distributions(config: TrainConfig, splits: list[str]) -> dict[str, iv.Space]:
    """Each requested split as a sampling distribution; raises ValueError on an unknown split."""
    task = config.task
    known = ["in", "ood", *iv.protocol_names()]
    expanded = [p for s in splits for p in (iv.protocol_names() if s == "protocols" else [s])]
    unknown = [s for s in expanded if s not in known]
    if unknown:
        raise ValueError(f"unknown split(s) {unknown}; allowed: {known} or 'protocols'")
    dists = {}
    for split in expanded:
        if split == "in":
            dists[split] = iv.distribution(task.stages[config.curriculum.stages[-1]])
        elif split == "ood":
            dists[split] = iv.distribution(task.ood or task.stages[config.curriculum.stages[-1]])
        else:
            dists[split] = iv.protocol(split, iv.distribution(task.stages.get("preliminary", "paper_fixed")))
    return dists


def load_policy(source: str | Path, device: str = "cpu") -> tuple[SAC, TrainConfig, Path]:
    """The agent of a run directory or checkpoint, with the run's config (stored in the checkpoint)."""
    path = resolve_source(source)
    extra = read_extra(path)
    record = extra.get("config") if isinstance(extra, dict) else None
    if not record:
        raise ValueError(f"{path} holds no run config (it was not written by trifinger_mj.train)")
    config = config_from_dict(record)
    env = config.task.make_env(config.curriculum.stages[-1])
    agent = SAC.for_spaces(env.observation_space, env.action_space, config.agent.__class__(
        **{**config.agent.to_dict(), "device": device, "cuda_graph": False}))
    load(path, agent, ("actor",))
    return agent, config, path


STRIKE_SECONDS = 0.5  # the trace summary's early window: how long a strike (on CausalWorld's actions) lasts


def trace_summary(trace: list[dict[str, float]], env: TriFingerEnv) -> str:
    """Three indented lines: when the episodes' outcomes settled, where block and fingers were at the end, and
    how often the actuators were at their torque limit early and late in the episode."""
    settled = np.array(settle_times(trace))
    last = [rows[-1] for rows in episodes_of(trace)]

    def median_of(key: str, scale: float = 100.0) -> float:
        return scale * float(np.median([row[key] for row in last]))

    early = [row["torque_limited"] for row in trace if row["time"] <= STRIKE_SECONDS + 1e-9]
    later = [row["torque_limited"] for row in trace if row["time"] > STRIKE_SECONDS + 1e-9]

    return (f"        outcome settled (fractional success within 0.01 of its last value) after "
            f"{np.median(settled):.2f} s (median; 90th percentile {np.percentile(settled, 90):.2f} s) "
            f"of {env.episode_seconds:g} s\n"
            f"        at the last step (medians): block {median_of('goal_distance'):.2f} cm from the goal, "
            f"moving at {median_of('block_speed'):.2f} cm/s; nearest fingertip "
            f"{median_of('nearest_fingertip'):.1f} cm from the block\n"
            f"        actuators at their torque limit (mean share): {np.mean(early):.2f} in the first "
            f"{STRIKE_SECONDS:g} s, {np.mean(later) if later else float('nan'):.2f} after")


def parse_scales(parser: argparse.ArgumentParser, text: str | None) -> list[float]:
    """--sensitivity's noise scales; a parser error names a value that is not a number >= 0."""
    if text is None:
        return []
    scales = []
    for item in text.split(","):
        try:
            scale = float(item)
        except ValueError:
            scale = -1.0
        if not scale >= 0:
            parser.error(f"--sensitivity takes comma-separated noise scales >= 0 in rad, got {item.strip()!r}")
        scales.append(scale)
    return scales


def sensitivity_summary(rows: list[dict]) -> str:
    """One indented line per noise scale: the spread of the outcome closed loop and open loop."""
    reference = rows[0]["fractional_success"]
    lines = [f"  start-pose sensitivity: the rest-pose episode ends at fractional success {reference:.3f}"]
    for scale in dict.fromkeys(row["scale"] for row in rows[1:]):
        def spread(loop: str) -> str:
            values = np.array([r["fractional_success"] for r in rows if r["scale"] == scale and r["loop"] == loop])
            return f"{values.mean():.3f} +- {values.std():.3f}"
        lines.append(f"        starts within {scale:g} rad: closed loop {spread('closed')}, "
                     f"open-loop replay {spread('open')}")
    return "\n".join(lines)


def write_csv(path: Path, rows: list[dict], fields: tuple[str, ...] | None = None) -> None:
    """Rows as CSV; the columns are `fields` (others ignored), else the first row's keys."""
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fields or list(rows[0]), extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


def save_gif(frames: list[np.ndarray], path: Path, fps: int = 25) -> None:
    from PIL import Image

    images = [Image.fromarray(frame) for frame in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0)


def record_videos(agent: SAC, config: TrainConfig, dist: iv.Space, episodes: int, out: Path) -> list[Path]:
    env = TriFingerEnv(**config.task.env, distribution=dist, render_mode="rgb_array", width=240, height=240)
    paths = []
    for k in range(episodes):
        obs, _ = env.reset(seed=config.eval.seed + k)
        frames, done = [env.render()], False
        while not done:
            obs, _, terminated, truncated, info = env.step(agent.act(obs, deterministic=True))
            frames.append(env.render())
            done = terminated or truncated
        path = out / f"episode_{k}.gif"
        save_gif(frames[:: max(1, len(frames) // 125)], path)  # at most ~125 frames
        paths.append(path)
    env.close()
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trifinger_mj.evaluate", description=__doc__.split("\n")[0])
    parser.add_argument("source", help="a run directory or a checkpoint file")
    parser.add_argument("--episodes", type=int, default=100, help="episodes per split (default 100)")
    parser.add_argument("--splits", default="in,ood", help="comma-separated: in, ood, P0..P11, protocols")
    parser.add_argument("--seed", type=int, help="first evaluation seed (default: the run's eval.seed)")
    parser.add_argument("--out", help="output directory (default: RUN_DIR/eval)")
    parser.add_argument("--joint-noise", type=float, help="start-pose noise in rad (default: the run's eval setting)")
    parser.add_argument("--video", type=int, default=0, help="record this many in-distribution episodes as GIFs")
    parser.add_argument("--trace", action="store_true", help="also write trace.csv (one row per step: block, "
                        "fingertips, torque limits, reward, success) and its plot trace.png")
    parser.add_argument("--sensitivity", metavar="SCALES", help="comma-separated start-pose noise scales in rad: "
                        "per scale, --episodes starts perturbed from the rest pose (block and goal of the first "
                        "in-distribution episode), closed loop and open loop (the rest-pose episode's actions "
                        "replayed)")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be at least 1, got {args.episodes}")
    scales = parse_scales(parser, args.sensitivity)
    torch.set_num_threads(args.threads)
    try:
        agent, config, path = load_policy(args.source)
        dists = split_distributions(config, [s.strip() for s in args.splits.split(",") if s.strip()])
    except (ValueError, FileNotFoundError) as err:
        print(f"evaluate: {err}", file=sys.stderr)
        return 2
    seed = config.eval.seed if args.seed is None else args.seed
    noise = config.eval.initial_joint_noise if args.joint_noise is None else args.joint_noise
    if noise < 0:
        print(f"evaluate: --joint-noise must be >= 0, got {noise}", file=sys.stderr)
        return 2
    if args.out:
        out = Path(args.out)
    else:  # another checkpoint's results must not replace the final ones, which analyze reads
        out = path.parent.parent / ("eval" if path.name in CHECKPOINT_NAMES else f"eval_{path.stem}")
    out.mkdir(parents=True, exist_ok=True)

    results, episode_rows, trace_rows = {}, [], []
    print(f"{path}: {config.task.name} task, {args.episodes} episodes per split from seed {seed}, "
          f"start-pose noise {noise} rad")
    for split, dist in dists.items():
        env = TriFingerEnv(**config.task.env, distribution=dist)
        trace = [] if args.trace else None
        rows = run_episodes(lambda o: agent.act(o, deterministic=True), env, args.episodes, seed, noise, trace)
        results[split] = summarize(rows)
        episode_rows += [{"split": split, **row} for row in rows]
        r = results[split]
        print(f"  {split:>4}: fractional success {r['fractional_success_mean']:.3f} +- {r['fractional_success_std']:.3f}"
              f" (episode mean {r['mean_fractional_success_mean']:.3f}), success rate {r['success_mean']:.2f}")
        if trace is not None:
            print(trace_summary(trace, env))
            trace_rows += [{"split": split, **row} for row in trace]

    meta = {"checkpoint": str(path.resolve()), "task": config.task.name, "seed": seed, "episodes": args.episodes,
            "initial_joint_noise": noise, "success_measure": "fractional (AABB over goal volume)"}
    (out / "results.json").write_text(json.dumps({"meta": meta, "splits": results}, indent=2))
    write_csv(out / "results.csv", [{"split": s, **r} for s, r in results.items()], SPLIT_FIELDS)
    write_csv(out / "per_episode.csv", episode_rows)
    written = "results.json, results.csv, per_episode.csv"
    if trace_rows:
        write_csv(out / "trace.csv", trace_rows)
        plot_trace(trace_rows, out / "trace.png")
        written += ", trace.csv, trace.png"
    in_distribution = dists.get("in", next(iter(dists.values())))  # what --sensitivity and --video use
    if scales:
        env = TriFingerEnv(**config.task.env, distribution=in_distribution)
        rows = start_sensitivity(lambda o: agent.act(o, deterministic=True), env, scales, args.episodes, seed)
        print(sensitivity_summary(rows))
        write_csv(out / "sensitivity.csv", rows)
        written += ", sensitivity.csv"
    if args.video:
        for gif in record_videos(agent, config, in_distribution, args.video, out):
            print(f"  video: {gif}")
    print(f"wrote {out}/{{{written}}}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
