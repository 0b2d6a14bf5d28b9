"""python -m trifinger_mj.evaluate RUN_DIR_OR_CHECKPOINT [--episodes 100] [--splits in,ood,protocols] [--video 2]
    [--trace] [--sensitivity 0.0001,0.001,0.01]

The deterministic policy of a run, on fixed evaluation seeds shared by every method, for:
- `in`: the task's training distribution (the last curriculum stage, e.g. Table 1's advanced task);
- `ood`: the task's out-of-distribution range (assets/spaces.yaml: size_ood, goal_ood, mass_ood); skipped,
  with a printed note and no row, on a task that has none (the fixed task);
- `P0` ... `P11`: CausalWorld's pushing protocols adapted to our variables (`protocols` for all twelve).
Per split: mean and standard deviation of the last-step fractional success, of its mean over the episode,
and the success rate. Writes results.json, results.csv and per_episode.csv to RUN_DIR/eval/ (the run's final
or latest checkpoint, which analyze reads), RUN_DIR/eval_<name>/ for any other checkpoint such as
checkpoints/best.pt, or --out. Also written there on request:
- --video N: the first N evaluated in-distribution episodes themselves (seeds seed, seed + 1, ..., with their
  start-pose noise) as GIFs, in_episode_K.gif (the first split's name when `in` is not evaluated), at real
  time (the env's control rate; at skip_frame 3 every 5th step), --video-size pixels square (default 480);
  rendering needs an offscreen OpenGL backend (MUJOCO_GL=egl or osmesa);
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
from trifinger_mj.lifetime import stop_with_launcher
from trifinger_mj.paths import FolderError, check_creatable
from trifinger_mj.transfer import CHECKPOINT_NAMES

SPLIT_FIELDS = ("split", "episodes", "fractional_success_mean", "fractional_success_std",
                "mean_fractional_success_mean", "mean_fractional_success_std", "success_mean", "success_std",
                "return_mean", "return_std", "iou_mean", "iou_std")


def _same_distribution(a: iv.Space, b: iv.Space) -> bool:
    return a.keys() == b.keys() and all(
        np.array_equal(a[k].low, b[k].low, equal_nan=True) and np.array_equal(a[k].high, b[k].high, equal_nan=True)
        and a[k].isotropic == b[k].isotropic for k in a)


def missing_ood(config: TrainConfig) -> str | None:
    """Why the task has no out-of-distribution split (no `ood` distribution, or the training one again), or None."""
    task = config.task
    trained_on = task.stages[config.curriculum.stages[-1]]
    if not task.ood:
        return f"task {task.name} has no out-of-distribution range (task.ood is null)"
    if task.ood == trained_on or _same_distribution(iv.distribution(task.ood), iv.distribution(trained_on)):
        return (f"task {task.name} has no out-of-distribution range (its ood distribution {task.ood} is the "
                f"training distribution {trained_on})")
    return None


def split_distributions(config: TrainConfig, splits: list[str]) -> dict[str, iv.Space]:
    """Each requested split as a sampling distribution; raises ValueError on an unknown split.

    `ood` is left out on a task without an out-of-distribution range (missing_ood says why)."""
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
            if missing_ood(config) is None:
                dists[split] = iv.distribution(task.ood)
        else:
            dists[split] = iv.protocol(split, iv.distribution(task.stages.get("preliminary", "paper_fixed")))
    return dists


def checkpoint_of(source: str | Path) -> Path:
    """The checkpoint a run directory (its final, else its latest one) or a checkpoint file names; raises
    ValueError naming `source` as given and what was looked for."""
    path = Path(source).expanduser()
    if path.is_dir():
        found = [path / "checkpoints" / n for n in CHECKPOINT_NAMES if (path / "checkpoints" / n).is_file()]
        if not found:
            raise ValueError(f"{source} is a folder without checkpoints/{' or checkpoints/'.join(CHECKPOINT_NAMES)}: "
                             "give a run's folder (runs/<condition>/seed=K) or a checkpoint file")
        return found[0]
    if not path.is_file():
        raise ValueError(f"{source} does not exist: give a run's folder (runs/<condition>/seed=K) or a checkpoint file")
    return path


def load_policy(source: str | Path, device: str = "cpu") -> tuple[SAC, TrainConfig, Path]:
    """The agent of a run directory or checkpoint, with the run's config (stored in the checkpoint)."""
    path = checkpoint_of(source)
    try:
        extra = read_extra(path)
    except ValueError as err:  # torch's unpickling errors run to a page
        raise ValueError(str(err).splitlines()[0].split(". ")[0]) from None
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


MIN_GIF_FRAME_MS = 20  # browsers show shorter GIF frames (1 cs) at 100 ms; GIF delays are whole centiseconds


def gif_timing(dt: float) -> tuple[int, int]:
    """(every how many env steps to keep a frame, frame duration in ms) for a GIF that plays at real time.

    GIF frame delays are whole centiseconds of at least MIN_GIF_FRAME_MS: at 25 Hz (skip_frame 10) every step
    is a 40 ms frame; at 83.3 Hz (skip_frame 3, 12 ms) every 5th step is a 60 ms frame.
    """
    for stride in range(1, 101):
        ms = stride * dt * 1000
        if ms >= MIN_GIF_FRAME_MS - 1e-6 and abs(ms / 10 - round(ms / 10)) < 1e-6:
            return stride, int(round(ms))
    stride = int(np.ceil(MIN_GIF_FRAME_MS / (dt * 1000) - 1e-9))  # no exact multiple: the nearest delay
    return stride, int(10 * round(stride * dt * 100))


def save_gif(frames: list, path: Path, duration_ms: int) -> None:
    """Frames (arrays or PIL images) as a looping GIF, each shown for `duration_ms`."""
    from PIL import Image

    images = [frame if isinstance(frame, Image.Image) else Image.fromarray(frame) for frame in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=duration_ms, loop=0)


class EpisodeVideos:
    """An evaluation's on_step hook: renders its first `episodes` episodes at real time, one GIF each.

    `env` is the evaluated env, made with render_mode="rgb_array"; rendering reads the simulation and changes
    nothing, so the recorded episodes are the evaluated ones (same seeds, same start-pose noise, same results).
    """

    def __init__(self, env: TriFingerEnv, episodes: int, out: Path, name: str) -> None:
        self.env, self.episodes, self.out, self.name = env, episodes, out, name
        self.stride, self.duration_ms = gif_timing(env.dt)
        self.paths: list[Path] = []
        self._frames: list = []

    def __call__(self, episode: int, step: int) -> None:
        if episode >= self.episodes:
            return
        if step == 0:
            self.close()  # the previous episode has ended
        if step % self.stride == 0:
            from PIL import Image

            self._frames.append(Image.fromarray(self.env.render()))  # a third of the array's memory

    def close(self) -> None:
        """Write the episode being recorded, if any."""
        if self._frames:
            path = self.out / f"{self.name}_episode_{len(self.paths)}.gif"
            save_gif(self._frames, path, self.duration_ms)
            self.paths.append(path)
            self._frames = []


def render_check(env_kwargs: dict, size: int) -> str | None:
    """Why the evaluated env cannot render offscreen at `size` pixels (no OpenGL backend, ...), or None."""
    try:
        env = TriFingerEnv(**env_kwargs, render_mode="rgb_array", width=size, height=size)
        env.reset(seed=0)
        env.render()
        env.close()
    except Exception as err:  # MuJoCo raises plain Exceptions for a missing GL context
        return f"{type(err).__name__}: {err}"
    return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m trifinger_mj.evaluate", description=__doc__.split("\n")[0])
    parser.add_argument("source", help="a run directory or a checkpoint file")
    parser.add_argument("--episodes", type=int, default=100, help="episodes per split (default 100)")
    parser.add_argument("--splits", default="in,ood", help="comma-separated: in, ood, P0..P11, protocols")
    parser.add_argument("--seed", type=int, help="first evaluation seed (default: the run's eval.seed)")
    parser.add_argument("--out", help="output directory (default: RUN_DIR/eval)")
    parser.add_argument("--joint-noise", type=float, help="start-pose noise in rad (default: the run's eval setting)")
    parser.add_argument("--video", type=int, default=0, help="record the first N evaluated in-distribution "
                        "episodes as GIFs, at real time")
    parser.add_argument("--video-size", type=int, default=480, help="video width and height in pixels (default 480)")
    parser.add_argument("--trace", action="store_true", help="also write trace.csv (one row per step: block, "
                        "fingertips, torque limits, reward, success) and its plot trace.png")
    parser.add_argument("--sensitivity", metavar="SCALES", help="comma-separated start-pose noise scales in rad: "
                        "per scale, --episodes starts perturbed from the rest pose (block and goal of the first "
                        "in-distribution episode), closed loop and open loop (the rest-pose episode's actions "
                        "replayed)")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    stop_with_launcher()  # under a study: stop when it dies
    if args.episodes < 1:
        parser.error(f"--episodes must be at least 1, got {args.episodes}")
    if args.video < 0:
        parser.error(f"--video must be >= 0 (episodes to record), got {args.video}")
    if args.video_size < 16:
        parser.error(f"--video-size must be at least 16 pixels, got {args.video_size}")
    scales = parse_scales(parser, args.sensitivity)
    torch.set_num_threads(args.threads)
    try:
        agent, config, path = load_policy(args.source)
        requested = [s.strip() for s in args.splits.split(",") if s.strip()]
        dists = split_distributions(config, requested)
    except (ValueError, FileNotFoundError) as err:
        print(f"evaluate: {err}", file=sys.stderr)
        return 2
    skipped = {"ood": missing_ood(config)} if "ood" in requested and "ood" not in dists else {}
    if not dists:
        print(f"evaluate: nothing to evaluate, nothing written: {skipped['ood']}; evaluate 'in' or a protocol")
        return 0
    # What --video records and --sensitivity perturbs: the in-distribution split, else the first one.
    video_split = "in" if "in" in dists else next(iter(dists))
    if args.video:
        problem = render_check(dict(config.task.env), args.video_size)
        if problem:
            print(f"evaluate: --video cannot render offscreen ({problem}); MuJoCo needs an OpenGL backend: "
                  "set MUJOCO_GL=egl or MUJOCO_GL=osmesa", file=sys.stderr)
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
    try:
        check_creatable(out, "--out")
    except FolderError as err:
        print(f"evaluate: {err}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)

    results, episode_rows, trace_rows = {}, [], []
    print(f"{path}: {config.task.name} task, {args.episodes} episodes per split from seed {seed}, "
          f"start-pose noise {noise} rad")
    for split, reason in skipped.items():
        print(f"  {split:>4}: skipped: {reason}")
    videos = None
    for split, dist in dists.items():
        if args.video and split == video_split:  # record the evaluated episodes themselves
            env = TriFingerEnv(**config.task.env, distribution=dist, render_mode="rgb_array",
                               width=args.video_size, height=args.video_size)
            videos = EpisodeVideos(env, min(args.video, args.episodes), out, split)
        else:
            env = TriFingerEnv(**config.task.env, distribution=dist)
        trace = [] if args.trace else None
        rows = run_episodes(lambda o: agent.act(o, deterministic=True), env, args.episodes, seed, noise, trace,
                            videos if split == video_split else None)
        if videos is not None and split == video_split:
            videos.close()
            env.close()
        results[split] = summarize(rows)
        episode_rows += [{"split": split, **row} for row in rows]
        r = results[split]
        print(f"  {split:>4}: fractional success {r['fractional_success_mean']:.3f} +- {r['fractional_success_std']:.3f}"
              f" (episode mean {r['mean_fractional_success_mean']:.3f}), success rate {r['success_mean']:.2f}")
        if "grasp_success_mean" in r:  # the grasp task's own measures (trifinger_mj.task.GraspTask.measures)
            print(f"        grasp success {r['grasp_success_mean']:.2f}, fingertips on the block at the end "
                  f"{r['tips_on_block_mean']:.2f} of 3, all three on it {r['enclosed_share_mean']:.0%} of the steps, "
                  f"block moved {r['block_displacement_mean'] * 100:.1f} cm, lifted {r['lift_seconds_mean']:.2f} s")
        if trace is not None:
            print(trace_summary(trace, env))
            trace_rows += [{"split": split, **row} for row in trace]

    meta = {"checkpoint": str(path.resolve()), "task": config.task.name, "seed": seed, "episodes": args.episodes,
            "initial_joint_noise": noise, "success_measure": "fractional (AABB over goal volume)"}
    if skipped:
        meta["skipped"] = skipped
    (out / "results.json").write_text(json.dumps({"meta": meta, "splits": results}, indent=2))
    write_csv(out / "results.csv", [{"split": s, **r} for s, r in results.items()], SPLIT_FIELDS)
    write_csv(out / "per_episode.csv", episode_rows)
    written = "results.json, results.csv, per_episode.csv"
    if trace_rows:
        write_csv(out / "trace.csv", trace_rows)
        plot_trace(trace_rows, out / "trace.png")
        written += ", trace.csv, trace.png"
    if scales:
        env = TriFingerEnv(**config.task.env, distribution=dists[video_split])
        rows = start_sensitivity(lambda o: agent.act(o, deterministic=True), env, scales, args.episodes, seed)
        print(sensitivity_summary(rows))
        write_csv(out / "sensitivity.csv", rows)
        written += ", sensitivity.csv"
    if videos is not None:
        if args.video > args.episodes:
            print(f"  video: {args.episodes} of the {args.video} requested: only {args.episodes} episodes were evaluated")
        for k, gif in enumerate(videos.paths):
            row = episode_rows[[r["split"] for r in episode_rows].index(video_split) + k]
            print(f"  video: {gif} ({video_split} episode {k}, seed {row['seed']}, fractional success "
                  f"{row['fractional_success']:.3f}; {1000 / videos.duration_ms:.3g} frames/s, real time)")
        written += "".join(f", {gif.name}" for gif in videos.paths)
    print(f"wrote {out}/{{{written}}}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
