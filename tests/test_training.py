"""The training loop on tiny budgets: logs, checkpoints, resume, transfer, curricula and the stop conditions."""

import dataclasses
import json
import time

import mujoco
import numpy as np
import pytest
import torch

from trifinger_mj.agent import SAC, SACConfig
from trifinger_mj.curriculum import CurriculumConfig
from trifinger_mj.env import PhysicsError, TriFingerEnv
from trifinger_mj.evaluation import EvalConfig
from trifinger_mj.config import TaskConfig
from trifinger_mj.provenance import STUDY_ENV
from trifinger_mj.training import EXIT_CODE_PREEMPTED, TrainingError, train
from trifinger_mj.transfer import TransferConfig, actor_fingerprint, apply_transfer

from helpers import TINY_AGENT, crash_at, interrupt_at, read_csv, tensorboard_steps, tiny_config, tiny_task

pytestmark = pytest.mark.integration


def test_train_writes_logs_and_checkpoints(tmp_path):
    summary = train(tiny_config(), tmp_path)
    assert summary["env_steps"] == 300 and summary["episodes"] == 12
    assert summary["updates"] == 300 - 50 + 1  # one update per env step from learning_starts on
    assert summary["versions"]["mujoco"] == mujoco.__version__ and summary["versions"]["torch"] == torch.__version__
    episodes = read_csv(tmp_path / "episodes.csv")
    assert [int(r["env_step"]) for r in episodes] == list(range(25, 301, 25))
    assert len(read_csv(tmp_path / "evaluations.csv")) == 1
    assert list((tmp_path / "tb").glob("events.out.tfevents.*"))
    data = torch.load(tmp_path / "checkpoints" / "final.pt", weights_only=True)
    assert data["parts"]["counters"]["env_steps"] == 300
    assert json.loads((tmp_path / "summary.json").read_text())["final_eval"]["episodes"] == 2
    # Rerunning a finished run does nothing and reports the same summary.
    assert train(tiny_config(), tmp_path)["env_steps"] == 300


def test_a_run_records_when_it_started_and_under_which_registration_through_resumes(tmp_path, monkeypatch):
    monkeypatch.setenv(STUDY_ENV, "final@0123abcd")
    train(tiny_config(total_steps=200), tmp_path)
    first = json.loads((tmp_path / "summary.json").read_text())
    assert first["launched_under"] == {"study": "final", "registration": "0123abcd"} and first["started_at"]
    monkeypatch.setenv(STUDY_ENV, "final@ffff")  # extended later under another registration
    time.sleep(1.1)
    extended = train(tiny_config(total_steps=300), tmp_path)
    assert extended["launched_under"] == first["launched_under"] and extended["started_at"] == first["started_at"]
    monkeypatch.delenv(STUDY_ENV)
    assert train(tiny_config(), tmp_path / "by_hand")["launched_under"] is None


def test_learning_rate_follows_its_schedule_over_the_run(tmp_path):
    agent = SACConfig(**{**TINY_AGENT.to_dict(), "lr": 1e-3, "lr_final": 1e-4})
    train(tiny_config(agent=agent), tmp_path)
    parts = torch.load(tmp_path / "checkpoints" / "final.pt", weights_only=True)["parts"]
    lrs = [parts[name]["param_groups"][0]["lr"] for name in ("actor_optimizer", "critic_optimizer", "alpha_optimizer")]
    assert lrs == [pytest.approx(1e-4)] * 3  # the last update ran at progress 1


def test_best_evaluated_agent_is_kept(tmp_path):
    summary = train(tiny_config(eval=EvalConfig(every=50, episodes=1), total_steps=200), tmp_path)
    evaluations = read_csv(tmp_path / "evaluations.csv")
    scores = [float(r["fractional_success_mean"]) for r in evaluations]
    best_step = int(evaluations[int(np.argmax(scores))]["env_step"])  # the first of equal scores
    assert summary["best_eval"] == {"env_step": best_step, "fractional_success_mean": max(scores)}
    best = torch.load(tmp_path / "checkpoints" / "best.pt", weights_only=True)
    assert best["parts"]["counters"]["env_steps"] == best_step


def test_sigterm_checkpoints_and_rerun_resumes_the_same_curve(tmp_path, monkeypatch):
    config = tiny_config(save_replay=True, eval=EvalConfig(every=100, episodes=1))
    train(config, tmp_path / "straight")

    interrupt_at(monkeypatch, 150)
    with pytest.raises(SystemExit) as stopped:
        train(config, tmp_path / "interrupted")
    assert stopped.value.code == EXIT_CODE_PREEMPTED
    assert (tmp_path / "interrupted" / "checkpoints" / "latest.pt").exists()
    rows = read_csv(tmp_path / "interrupted" / "episodes.csv")
    assert int(rows[-1]["env_step"]) == 150  # stopped at the end of the episode in progress
    monkeypatch.undo()
    train(config, tmp_path / "interrupted")

    def curve(name, fields=("env_step", "episode", "stage", "return", "fractional_success")):
        return [tuple(r[f] for f in fields) for r in read_csv(tmp_path / name / "episodes.csv")]

    assert curve("interrupted") == curve("straight")  # no gap, no duplicate, same numbers
    evals = [r["env_step"] for r in read_csv(tmp_path / "interrupted" / "evaluations.csv")]
    assert evals == [r["env_step"] for r in read_csv(tmp_path / "straight" / "evaluations.csv")]


def test_a_crash_resumes_from_the_last_checkpoint_and_keeps_its_tensorboard_points(tmp_path, monkeypatch):
    config = tiny_config(eval=EvalConfig(every=100, episodes=1))  # evaluated where checkpointed
    crash_at(monkeypatch, 150, config, tmp_path)
    # TensorBoard reads event files in name order, and a name starts with its creation time in seconds; two
    # writers in one process within a second (only a test makes those) would sort by a counter instead.
    time.sleep(1.1)
    train(config, tmp_path)  # resumes at the checkpoint of step 100, whose evaluation was logged before it
    evals = [int(r["env_step"]) for r in read_csv(tmp_path / "evaluations.csv")]
    assert evals == [100, 200, 300]
    assert tensorboard_steps(tmp_path, "eval/fractional_success_mean") == evals


def test_resume_without_replay_refills_before_updating(tmp_path, monkeypatch):
    config = tiny_config(save_replay=False)
    interrupt_at(monkeypatch, 200)
    with pytest.raises(SystemExit):
        train(config, tmp_path)
    monkeypatch.undo()
    summary = train(config, tmp_path)
    assert summary["env_steps"] == 300
    steps = [int(r["env_step"]) for r in read_csv(tmp_path / "episodes.csv")]
    assert steps == sorted(set(steps)) and steps[-1] == 300


def test_resuming_with_other_settings_fails_and_more_steps_extend(tmp_path, monkeypatch):
    interrupt_at(monkeypatch, 100)
    with pytest.raises(SystemExit):
        train(tiny_config(), tmp_path)
    monkeypatch.undo()
    with pytest.raises(ValueError, match=r"other settings \(seed: 0 -> 1\)"):
        train(tiny_config(seed=1), tmp_path)
    bigger = dataclasses.replace(TINY_AGENT, hidden_sizes=(64, 64))  # named as a setting, not a shape error
    with pytest.raises(ValueError, match=r"other settings \(agent.hidden_sizes: \[32, 32\] -> \[64, 64\]\)"):
        train(tiny_config(agent=bigger), tmp_path)
    assert train(tiny_config(total_steps=350), tmp_path)["env_steps"] == 350
    with pytest.raises(ValueError, match=r"holds a finished run with other settings \(seed: 0 -> 1\)"):
        train(tiny_config(seed=1, total_steps=350), tmp_path)


def test_extending_a_run_keeps_its_saved_replay_buffer(tmp_path, monkeypatch, capsys):
    interrupt_at(monkeypatch, 100)
    with pytest.raises(SystemExit):
        train(tiny_config(save_replay=True), tmp_path)  # buffer capacity min(buffer_size, total_steps) = 300
    monkeypatch.undo()
    assert train(tiny_config(save_replay=True, total_steps=400, quiet=False), tmp_path)["env_steps"] == 400
    assert "replay buffer of capacity 300 loaded into 400 slots (100 transitions kept)" in capsys.readouterr().err


def _agent_for(task: TaskConfig) -> SAC:
    env = task.make_env("advanced")
    return SAC.for_spaces(env.observation_space, env.action_space, TINY_AGENT)


def test_whole_and_policy_transfer(tmp_path):
    train(tiny_config(), tmp_path / "source")
    source = SAC.for_spaces(TriFingerEnv(intervention_space="paper").observation_space,
                            TriFingerEnv().action_space, TINY_AGENT)
    from trifinger_mj.agent import load
    load(tmp_path / "source" / "checkpoints" / "final.pt", source)

    whole = _agent_for(tiny_task("goal"))
    info = apply_transfer(whole, TransferConfig("whole", str(tmp_path / "source")))
    assert info["parts"] == ["actor", "critic", "critic_target", "log_alpha"] and info["source_env_steps"] == 300
    for a, b in zip(whole.actor.parameters(), source.actor.parameters()):
        torch.testing.assert_close(a, b)
    for a, b in zip(whole.critic.parameters(), source.critic.parameters()):
        torch.testing.assert_close(a, b)
    torch.testing.assert_close(whole.log_alpha, source.log_alpha)

    torch.manual_seed(123)
    policy = _agent_for(tiny_task("goal"))
    fresh_critic = [p.detach().clone() for p in policy.critic.parameters()]
    policy_info = apply_transfer(policy, TransferConfig("policy", str(tmp_path / "source" / "checkpoints" / "final.pt")))
    # which source agent each loaded: the same one, so their seeds pair; a fresh actor is another agent
    assert policy_info["source_fingerprint"] == info["source_fingerprint"] == actor_fingerprint(source.actor)
    assert actor_fingerprint(_agent_for(tiny_task("goal")).actor) != info["source_fingerprint"]
    for a, b in zip(policy.actor.parameters(), source.actor.parameters()):
        torch.testing.assert_close(a, b)
    for a, b in zip(policy.critic.parameters(), fresh_critic):
        torch.testing.assert_close(a, b)  # untouched
    assert not torch.equal(policy.log_alpha, source.log_alpha) or source.log_alpha.item() == 0.0

    env = tiny_task("goal").make_env("advanced")  # a fixed temperature is the run's own, not inherited
    fixed = SAC.for_spaces(env.observation_space, env.action_space,
                           dataclasses.replace(TINY_AGENT, alpha=0.001, learn_alpha=False))
    info = apply_transfer(fixed, TransferConfig("whole", str(tmp_path / "source")))
    assert info["parts"] == ["actor", "critic", "critic_target"]
    assert fixed.alpha.item() == pytest.approx(0.001) and source.alpha.item() != pytest.approx(0.001)


def test_transfer_run_fine_tunes_and_across_task_from_grasp(tmp_path):
    train(tiny_config(task=tiny_task("grasp", task="grasp", reward=None)), tmp_path / "grasp")
    summary = train(tiny_config(task=tiny_task("goal"), transfer=TransferConfig("whole", str(tmp_path / "grasp"))),
                    tmp_path / "push")
    assert summary["transfer"]["mode"] == "whole" and summary["env_steps"] == 300


def test_transfer_that_does_not_fit_fails_before_training(tmp_path):
    train(tiny_config(task=tiny_task(observe_context=["block_mass", "block_friction"])), tmp_path / "aware")
    with pytest.raises(ValueError, match=r"checkpoint part 'actor' does not fit: .* shape \[32, 58\] in the file but \[32, 56\]"):
        train(tiny_config(transfer=TransferConfig("policy", str(tmp_path / "aware"))), tmp_path / "target")
    assert not (tmp_path / "target" / "episodes.csv").exists()
    with pytest.raises(ValueError, match="does not exist"):
        train(tiny_config(transfer=TransferConfig("whole", str(tmp_path / "nowhere"))), tmp_path / "t2")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="without checkpoints/final.pt"):
        train(tiny_config(transfer=TransferConfig("whole", str(tmp_path / "empty"))), tmp_path / "t3")


def _record_distributions(monkeypatch) -> list:
    """The distributions every env is set to, in order (at construction too)."""
    calls, original = [], TriFingerEnv.set_distribution

    def record(self, distribution):
        calls.append(distribution)
        return original(self, distribution)

    monkeypatch.setattr(TriFingerEnv, "set_distribution", record)
    return calls


def test_two_stage_curriculum_switches_distribution(tmp_path, monkeypatch):
    config = tiny_config(task=tiny_task("goal"), curriculum=CurriculumConfig("two", ("preliminary", "advanced"), (100,)))
    calls = _record_distributions(monkeypatch)
    summary = train(config, tmp_path)
    assert summary["stage_switches"] == [100]
    stages = [int(r["stage"]) for r in read_csv(tmp_path / "episodes.csv")]
    assert stages == [0] * 4 + [1] * 8
    # Built at the preliminary stage (training env) and the advanced one (evaluation env), then switched.
    assert calls == ["paper_fixed", "goal_advanced", "goal_advanced"]


def test_resuming_mid_curriculum_restores_the_stage_and_its_distribution(tmp_path, monkeypatch):
    config = tiny_config(task=tiny_task("goal"), curriculum=CurriculumConfig("two", ("preliminary", "advanced"), (100,)))
    train(config, tmp_path / "straight")
    interrupt_at(monkeypatch, 150)
    with pytest.raises(SystemExit):
        train(config, tmp_path / "resumed")
    monkeypatch.undo()
    calls = _record_distributions(monkeypatch)
    summary = train(config, tmp_path / "resumed")
    # Built as a fresh run would be, then the resumed stage's distribution (no second switch).
    assert calls == ["paper_fixed", "goal_advanced", "goal_advanced"] and summary["stage_switches"] == [100]

    def curve(name):
        return [(r["env_step"], r["stage"], r["fractional_success"]) for r in read_csv(tmp_path / name / "episodes.csv")]

    assert [row[:2] for row in curve("resumed")] == [row[:2] for row in curve("straight")]


def test_nan_loss_stops_and_keeps_the_last_checkpoint(tmp_path, monkeypatch):
    original = SAC.metrics

    def metrics(self):
        values = original(self)
        if self.num_updates > 160:
            values["critic_loss"] = float("nan")
        return values

    monkeypatch.setattr(SAC, "metrics", metrics)
    with pytest.raises(TrainingError, match=r"non-finite \['critic_loss'\] at env step 250"):
        train(tiny_config(), tmp_path)
    saved = torch.load(tmp_path / "checkpoints" / "latest.pt", weights_only=True)
    assert saved["parts"]["counters"]["env_steps"] == 200
    assert not (tmp_path / "checkpoints" / "final.pt").exists()


def test_physics_blow_up_stops_the_run(tmp_path, monkeypatch):
    original = TriFingerEnv.step

    def step(self, action):
        if self.sim.data.time > 0.5 and self.distribution:
            raise PhysicsError("the block fell through the floor (z = -0.100 m)")
        return original(self, action)

    monkeypatch.setattr(TriFingerEnv, "step", step)
    with pytest.raises(TrainingError, match=r"physics blow-up at env step \d+: the block fell through the floor"):
        train(tiny_config(), tmp_path)


@pytest.mark.parametrize("overrides, message", [
    (dict(total_steps=0), "total_steps=0 must be positive"),
    (dict(curriculum=CurriculumConfig("two", ("preliminary", "advanced"), (400,))), "reaches past the budget"),
    (dict(checkpoint_every=0), "checkpoint_every=0 must be a positive integer"),
])
def test_bad_run_configs(overrides, message):
    with pytest.raises(ValueError, match=message):
        tiny_config(**overrides)


def test_bad_task_configs():
    with pytest.raises(ValueError, match="unknown distribution 'size_giant'"):
        TaskConfig("size", stages={"advanced": "size_giant"})
    with pytest.raises(ValueError, match=r"unknown stages \['expert'\]"):
        TaskConfig("size", stages={"expert": "paper_fixed"})
    with pytest.raises(ValueError, match=r"curriculum three needs stages \['intermediate'\]"):
        tiny_config(task=TaskConfig("x", env={}, stages={"preliminary": "paper_fixed", "advanced": "paper_fixed"}),
                    curriculum=CurriculumConfig("three", ("preliminary", "intermediate", "advanced")))
    with pytest.raises(ValueError, match="needs transfer.source"):
        TransferConfig("whole")
