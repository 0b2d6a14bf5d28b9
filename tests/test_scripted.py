import pytest

from trifinger_mj.env import TriFingerEnv
from trifinger_mj.evaluation import run_episodes
from trifinger_mj.scripted import ScriptedPush, main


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
