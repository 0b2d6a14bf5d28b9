"""Scripted demonstrations in the learner's replay: what the buffer holds, the settings' checks, and a run
that samples them and resumes exactly."""

import csv
import json

import numpy as np
import pytest
import torch

from trifinger_mj.agent import SAC, ReplayBuffer, SACConfig
from trifinger_mj.agent.population import Population
from trifinger_mj.agent.replay import Batch, MixedReplay
from trifinger_mj.agent.sac import cloned_actor_loss
from trifinger_mj.checks import InvalidValue
from trifinger_mj.demonstrations import DemoConfig, demonstration_buffer, make_demonstrations, scripted_policy
from trifinger_mj.env import TriFingerEnv
from trifinger_mj.evaluation import EvalConfig
from trifinger_mj.scripted import ScriptedGrasp, ScriptedPush
from trifinger_mj.training import Run, train
from trifinger_mj.transfer import TransferConfig

from helpers import assert_members_update_as_alone, interrupt_at, tiny_config, tiny_task, update_alike

pytestmark = pytest.mark.integration



def grasp_env(**env) -> TriFingerEnv:
    return TriFingerEnv(task="grasp", reward="paper", intervention_space="paper", distribution="paper_fixed",
                        episode_seconds=1.0, max_target_step=0.03, **env)


def test_demonstrations_hold_the_scripted_grasps_and_their_rewards():
    env = grasp_env()
    buffer = ReplayBuffer(10 * env.max_episode_steps, env.observation_space.shape[0], 9)
    scores = demonstration_buffer(DemoConfig(episodes=3), env, buffer, seed=7)
    steps = env.max_episode_steps
    assert len(buffer) == scores["transitions"] == 3 * steps
    assert scores["grasp_success_mean"] == 1.0  # the still grasp's known answer (tests/test_scripted.py)
    # The stored rewards are the env's: each episode's sum is its return, and only time-outs end them.
    returns = buffer.rewards[:len(buffer)].numpy().reshape(3, steps).sum(axis=1)
    assert np.isclose(returns.mean(), scores["return_mean"], rtol=1e-5)
    assert not buffer.dones[:len(buffer)].any()
    # Each episode starts from its own noisy pose: no two first observations alike.
    firsts = buffer.obs[::steps][:3].numpy()
    assert len({tuple(np.round(f, 6)) for f in firsts}) == 3
    with pytest.raises(ValueError, match=f"needs an empty buffer, got one with {3 * steps} transitions"):
        demonstration_buffer(DemoConfig(episodes=1), env, buffer, seed=7)


def test_the_fixed_push_gets_the_scripted_push():
    env = TriFingerEnv(task="push", reward="paper", intervention_space="paper", distribution="paper_fixed",
                       episode_seconds=2.0)
    buffer = ReplayBuffer(2 * env.max_episode_steps, env.observation_space.shape[0], 9)
    scores = demonstration_buffer(DemoConfig(episodes=2), env, buffer, seed=3)
    assert isinstance(scripted_policy(env), ScriptedPush) and isinstance(scripted_policy(grasp_env()), ScriptedGrasp)
    assert len(buffer) == 2 * env.max_episode_steps and "grasp_success_mean" not in scores
    assert np.isfinite(scores["return_mean"])


def test_demonstrations_are_the_same_for_the_same_seed_and_stored_like_the_learners():
    env = grasp_env()
    like = ReplayBuffer(100, env.observation_space.shape[0], 9, n_step=3, gamma=0.9)
    a, _ = make_demonstrations(DemoConfig(episodes=2), env, like, run_seed=0)
    b, _ = make_demonstrations(DemoConfig(episodes=2), grasp_env(), like, run_seed=0)
    c, _ = make_demonstrations(DemoConfig(episodes=2), grasp_env(), like, run_seed=1)
    assert a.n_step == 3 and a.capacity == 2 * env.max_episode_steps
    assert (a.obs == b.obs).all() and (a.rewards == b.rewards).all() and (a.dones == b.dones).all()
    assert not (a.obs == c.obs).all()  # another run's seed: other start poses


@pytest.mark.parametrize("overrides, message", [
    (dict(episodes=-1), "demos.episodes=-1"),
    (dict(fraction=1.0), "demos.fraction=1.0"),
    (dict(joint_noise=-0.1), "demos.joint_noise=-0.1"),
])
def test_bad_demo_settings(overrides, message):
    with pytest.raises(InvalidValue, match=message):
        DemoConfig(**overrides)


def test_demos_need_a_scripted_task_and_no_source_buffer(tmp_path):
    with pytest.raises(ValueError, match=r"demos.episodes=2: the scripts are written for .*trains on \['goal_advanced'\]"):
        tiny_config(task=tiny_task("goal"), demos=DemoConfig(episodes=2))
    source = tmp_path / "source.pt"
    with pytest.raises(ValueError, match="demos.episodes=2 and transfer.replay=true"):
        tiny_config(demos=DemoConfig(episodes=2), transfer=TransferConfig("whole", str(source), replay=True))


def test_a_run_samples_its_demonstrations_and_resumes_exactly(tmp_path, monkeypatch):
    config = tiny_config(task=tiny_task(task="grasp", reward="paper", max_target_step=0.03), save_replay=True,
                         demos=DemoConfig(episodes=2), eval=EvalConfig(every=100, episodes=1))
    run = Run(config, tmp_path / "look")
    run.start()
    assert isinstance(run.sampler, MixedReplay) and len(run.sampler.offline) == 2 * run.env.max_episode_steps
    assert run.sampler.fraction == 0.5
    run.close()

    summary = train(config, tmp_path / "straight")
    assert summary["demonstrations"]["grasp_success_mean"] == 1.0
    interrupt_at(monkeypatch, 150)
    with pytest.raises(SystemExit):
        train(config, tmp_path / "interrupted")
    monkeypatch.undo()
    train(config, tmp_path / "interrupted")

    def curve(name):
        with open(tmp_path / name / "episodes.csv", newline="") as f:
            return [(r["env_step"], r["return"]) for r in csv.DictReader(f)]

    assert curve("interrupted") == curve("straight")  # demonstrations and their sampler's place restored
    assert json.loads((tmp_path / "interrupted" / "summary.json").read_text())["demonstrations"] == \
        summary["demonstrations"]


def _agent(seed=5):
    torch.manual_seed(seed)
    return SAC(6, 3, SACConfig(hidden_sizes=(16, 16), batch_size=8, device="cpu"))


def _batch(seed=0, n=8):
    g = torch.Generator().manual_seed(seed)
    return Batch(torch.randn(n, 6, generator=g), torch.rand(n, 3, generator=g) * 1.8 - 0.9, torch.randn(n, generator=g),
                 torch.randn(n, 6, generator=g), torch.zeros(n))


def test_the_cloning_term_is_the_squared_distance_to_the_demonstrated_actions_times_mean_q():
    agent = _agent()
    demo = torch.tensor([[0.5, -0.25, 0.0], [0.1, 0.2, -0.3]])
    mean = torch.atanh(torch.cat([demo, torch.zeros(2, 3)]))  # rows 0-1 act as demonstrated, rows 2-3 are not demos
    q_pi = torch.tensor([[-2.0, -4.0, 1.0, 3.0], [-3.0, -1.0, 2.0, 5.0]])  # min over the twin: -3, -4, 1, 3
    loss_pi, weight = torch.tensor(7.0), torch.tensor(0.5)
    assert cloned_actor_loss(loss_pi, q_pi, agent.actor, mean, demo, weight) == pytest.approx(7.0)
    shifted = mean.clone()
    shifted[0] = torch.atanh(demo[0] + torch.tensor([0.1, 0.0, 0.0]))
    shifted[1] = torch.atanh(demo[1] - torch.tensor([0.0, 0.2, 0.0]))
    # distance (0.01 + 0.04) / 2 = 0.025; mean |min Q| = (3 + 4 + 1 + 3) / 4 = 2.75
    expected = 7.0 + 0.5 * 2.75 * 0.025
    assert cloned_actor_loss(loss_pi, q_pi, agent.actor, shifted, demo, weight).item() == pytest.approx(expected, rel=1e-5)


def test_cloning_at_weight_0_changes_nothing_and_a_heavy_one_pulls_the_actions_to_the_demonstrations():
    free, idle, cloning = _agent(), _agent(), _agent()
    idle.set_cloning(4, 0.0)
    cloning.set_cloning(4, 50.0)
    assert idle.clone_rows == 0 and cloning.clone_rows == 4
    demo_obs, demo_actions = torch.randn(4, 6, generator=torch.Generator().manual_seed(9)), \
        torch.tensor([[0.6, -0.6, 0.3]] * 4)
    batches = []
    for s in range(300):
        b = _batch(s)
        batches.append(Batch(torch.cat([demo_obs, b.obs[4:]]), torch.cat([demo_actions, b.actions[4:]]), *b[2:]))
    update_alike([free, idle, cloning], batches)
    with torch.no_grad():
        error = lambda agent: (agent.actor.deterministic(demo_obs) - demo_actions).abs().max().item()
        assert error(cloning) < 0.1 and error(cloning) < 0.25 * error(free)
    with pytest.raises(ValueError, match="rows >= 0 and weight >= 0, got rows=4, weight=-1"):
        cloning.set_cloning(4, -1)


def test_a_population_clones_as_its_members_would_alone(monkeypatch):
    agents = [_agent(1), _agent(2), _agent(3)]
    for agent, weight in zip(agents, (0.0, 1.0, 5.0)):
        agent.set_cloning(4, weight)
    monkeypatch.setattr(torch, "randn_like", lambda t, **kw: torch.zeros_like(t))
    population, _ = assert_members_update_as_alone(agents, lambda n, k: _batch(10 * n + k), 4)
    assert population.clone_rows == 4 and population.clone_weight.tolist() == [0.0, 1.0, 5.0]
    agents[2].set_cloning(2, 1.0)
    with pytest.raises(ValueError, match=r"one number of batch rows, got \[2, 4\]"):
        Population(agents)
    with pytest.raises(ValueError, match="demos.clone_weight=1.0 .* needs a fixed demos.fraction"):
        DemoConfig(episodes=1, fraction=None, clone_weight=1.0)
