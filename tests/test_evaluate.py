"""evaluate's videos (the evaluated episodes, at real time) and its splits on a task without an OOD range."""

import json

import numpy as np
import pytest

from trifinger_mj import evaluate
from trifinger_mj.env import TriFingerEnv
from trifinger_mj.evaluation import run_episodes
from trifinger_mj.training import train

from helpers import tiny_config, tiny_task

pytestmark = pytest.mark.integration



@pytest.fixture(scope="module")
def offscreen_gl():
    """Skip when MuJoCo has no offscreen OpenGL backend here (MUJOCO_GL=egl or osmesa)."""
    problem = evaluate.render_check({"episode_seconds": 0.1}, 16)
    if problem:
        pytest.skip(f"no offscreen OpenGL backend: {problem}")


@pytest.fixture(scope="module")
def fixed_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("sweep") / "task=fixed" / "seed=0"
    train(tiny_config(total_steps=100), run)  # the fixed task: its ood distribution is its training one
    return run


def gif_frames(path):
    from PIL import Image

    with Image.open(path) as gif:
        durations, frames = [], []
        for i in range(gif.n_frames):
            gif.seek(i)
            durations.append(gif.info["duration"])
            frames.append(np.asarray(gif.convert("RGB"), dtype=np.int16))
    return durations, frames


def test_gif_timing_is_real_time_in_whole_centiseconds():
    assert evaluate.gif_timing(0.04) == (1, 40)  # skip_frame 10: every step, 25 frames/s
    assert evaluate.gif_timing(0.012) == (5, 60)  # skip_frame 3: every 5th step
    for dt in (0.004, 0.008, 0.012, 0.02, 0.04, 0.08):
        stride, ms = evaluate.gif_timing(dt)
        assert ms >= evaluate.MIN_GIF_FRAME_MS and ms % 10 == 0
        assert ms == pytest.approx(stride * dt * 1000)


@pytest.mark.parametrize("skip_frame", [10, 3])
def test_videos_are_the_evaluated_episodes_at_real_time(offscreen_gl, tmp_path, skip_frame):
    kwargs = {"intervention_space": "paper", "distribution": "paper_fixed", "episode_seconds": 0.6,
              "skip_frame": skip_frame}
    policy = lambda obs: np.sin(10 * obs[1:10])  # noqa: E731  (reacts to the joints: start noise matters)
    plain = run_episodes(policy, TriFingerEnv(**kwargs), 2, seed=7, initial_joint_noise=0.05)
    env = TriFingerEnv(**kwargs, render_mode="rgb_array", width=48, height=48)
    videos = evaluate.EpisodeVideos(env, 2, tmp_path, "in")
    recorded = run_episodes(policy, env, 3, seed=7, initial_joint_noise=0.05, on_step=videos)
    videos.close()
    assert recorded[:2] == plain  # rendering changes nothing: the videos show the evaluated episodes
    assert [p.name for p in videos.paths] == ["in_episode_0.gif", "in_episode_1.gif"]  # only the first two
    steps = env.max_episode_steps
    stride, _ = evaluate.gif_timing(env.dt)
    first, second = (gif_frames(p) for p in videos.paths)
    for durations, frames in (first, second):
        assert len(frames) == steps // stride + 1  # the reset and every stride-th step
        assert frames[0].shape == (48, 48, 3)
        # Real time: each frame lasts as long as the steps it stands for, so the frames after the reset's
        # play for the episode's simulated time (to within one frame when the stride does not divide it).
        assert set(durations) == {round(stride * env.dt * 1000)}
        assert (len(frames) - 1) * durations[0] == pytest.approx(steps * env.dt * 1000, abs=stride * env.dt * 1000)
    # Different seeds and start poses: different videos, from the first frame on.
    assert np.abs(first[1][0] - second[1][0]).max() > 0


def test_evaluate_video_and_a_task_without_an_ood_range(offscreen_gl, fixed_run, tmp_path, capsys):
    out = tmp_path / "eval"
    assert evaluate.main([str(fixed_run), "--episodes", "2", "--splits", "in,ood", "--seed", "5",
                          "--joint-noise", "0.05", "--video", "3", "--video-size", "40", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "ood: skipped: task fixed has no out-of-distribution range (its ood distribution paper_fixed is the " \
           "training distribution paper_fixed)" in printed
    results = json.loads((out / "results.json").read_text())
    assert set(results["splits"]) == {"in"}  # no row pretending to be OOD
    assert "ood" in results["meta"]["skipped"]
    assert "ood" not in (out / "results.csv").read_text() and "ood" not in (out / "per_episode.csv").read_text()
    assert "video: 2 of the 3 requested" in printed
    assert "in episode 0, seed 5," in printed and "in episode 1, seed 6," in printed
    assert "25 frames/s, real time" in printed
    (d0, f0), (d1, f1) = gif_frames(out / "in_episode_0.gif"), gif_frames(out / "in_episode_1.gif")
    assert f0[0].shape == (40, 40, 3) and set(d0) == set(d1) == {40}
    assert len(f0) == len(f1) == 26  # 1 s at 25 Hz, and the reset
    assert any(np.abs(a - b).max() > 0 for a, b in zip(f0, f1))  # the start noise differs per episode


def test_evaluate_only_ood_on_a_task_without_one_writes_nothing(fixed_run, tmp_path, capsys):
    out = tmp_path / "eval"
    assert evaluate.main([str(fixed_run), "--episodes", "1", "--splits", "ood", "--out", str(out)]) == 0
    assert "nothing to evaluate, nothing written: task fixed has no out-of-distribution range" in capsys.readouterr().out
    assert not (out / "results.json").exists()


def test_missing_ood_names_the_reason():
    config = tiny_config(task=tiny_task())
    assert "is the training distribution paper_fixed" in evaluate.missing_ood(config)
    task = tiny_task("goal")  # trains on goal_advanced, ood paper_fixed
    assert evaluate.missing_ood(tiny_config(task=task)) is None
    no_ood = type(task)(task.name, env=task.env, stages=task.stages, ood=None)
    assert evaluate.missing_ood(tiny_config(task=no_ood)) == "task goal has no out-of-distribution range (task.ood is null)"
    assert set(evaluate.split_distributions(tiny_config(task=no_ood), ["in", "ood", "P0"])) == {"in", "P0"}


def test_evaluate_refuses_bad_video_arguments(fixed_run, capsys):
    with pytest.raises(SystemExit):
        evaluate.main([str(fixed_run), "--video", "-1"])
    assert "--video must be >= 0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        evaluate.main([str(fixed_run), "--video", "1", "--video-size", "8"])
    assert "--video-size must be at least 16 pixels" in capsys.readouterr().err
