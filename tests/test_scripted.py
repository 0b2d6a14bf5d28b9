import pytest

from trifinger_mj.env import TriFingerEnv
from trifinger_mj.evaluation import run_episodes
from trifinger_mj.scripted import ScriptedGrasp, ScriptedPush, main

pytestmark = pytest.mark.unit


def test_a_slow_scripted_push_puts_the_block_on_the_goal():
    # A check of the physics as much as of the script: contacts, friction and torque limits must let two
    # fingertips push the fixed task's block onto its goal from perturbed start poses.
    env = TriFingerEnv(task="push", reward="paper", intervention_space="paper", episode_seconds=5.0)
    rows = run_episodes(ScriptedPush(env, speed=0.1), env, episodes=3, seed=20_000, initial_joint_noise=0.02)
    assert all(row["fractional_success"] > 0.9 for row in rows)
    # Nothing carries over from one episode to the next: a fresh script on the second seed does the same.
    again = run_episodes(ScriptedPush(env, speed=0.1), env, episodes=1, seed=20_001, initial_joint_noise=0.02)
    assert again[0]["return"] == rows[1]["return"]


def test_bad_speed_is_refused(capsys):
    env = TriFingerEnv(task="push", reward="paper", intervention_space="paper", episode_seconds=1.0)
    with pytest.raises(ValueError, match="speed must be > 0 m/s, got 0"):
        ScriptedPush(env, speed=0)
    with pytest.raises(SystemExit):
        main(["--speed", "-1"])
    assert "need --speed > 0" in capsys.readouterr().err


def test_a_scripted_still_grasp_counts_as_a_grasp_and_its_terms_add_up():
    # The known answer for the grasp measures: three fingertips held at the faces, the block left where it is.
    env = TriFingerEnv(task="grasp", intervention_space="paper", distribution="paper_fixed", episode_seconds=2.0)
    rows = run_episodes(ScriptedGrasp(env, gap=0.0), env, episodes=2, seed=20_000, initial_joint_noise=0.02)
    for row in rows:
        assert row["grasp_success"] == 1.0 and row["tips_on_block"] == 3
        assert row["block_displacement"] < 0.002 and row["block_path"] >= row["block_displacement"]
        terms = row["return_distance"] + row["return_block_motion"] + row["return_approach"]
        assert terms == pytest.approx(row["return"])
        assert row["return_block_motion"] == pytest.approx(-250 * env.dt * row["block_path"])


def test_the_still_grasp_presets_weigh_only_the_block_motion():
    paper = TriFingerEnv(task="grasp", intervention_space="paper", distribution="paper_fixed", episode_seconds=1.0)
    still = TriFingerEnv(task="grasp", reward="still_100x", intervention_space="paper", distribution="paper_fixed",
                         episode_seconds=1.0)
    a = run_episodes(ScriptedGrasp(paper), paper, episodes=1, seed=20_000)[0]
    b = run_episodes(ScriptedGrasp(still), still, episodes=1, seed=20_000)[0]
    assert b["return_distance"] == a["return_distance"] and b["return_approach"] == a["return_approach"]
    assert b["return_block_motion"] == pytest.approx(100 * a["return_block_motion"])


def test_bad_grasp_settings_are_refused(capsys):
    env = TriFingerEnv(task="grasp", intervention_space="paper", episode_seconds=1.0)
    with pytest.raises(ValueError, match=r"gap must be within \[0, 0.0050\] m .* got 0.01"):
        ScriptedGrasp(env, gap=0.01)
    with pytest.raises(SystemExit):
        main(["--task", "grasp", "--reward", "firm"])
    assert "unknown grasp reward 'firm'; allowed: ['paper', 'still_100x', 'still_10x']" in capsys.readouterr().err
