"""The population: K SACs in one batched update, tested against K single agents, and trained as K runs."""

from __future__ import annotations

import copy
import dataclasses
import os
import signal

import gymnasium as gym
import numpy as np
import pytest
import torch

from trifinger_mj.agent import RESUME, SAC, ReplayBuffer, SACConfig, load, save
from trifinger_mj.agent.population import Population
from trifinger_mj.agent.replay import Batch
from trifinger_mj.curriculum import STAGE_NAMES
from trifinger_mj.env import EnvBatch, PhysicsError, TriFingerEnv
from trifinger_mj.evaluation import EvalConfig
from trifinger_mj.run_log import RunLog
from trifinger_mj.population_training import train_population
from trifinger_mj.training import EXIT_CODE_PREEMPTED, train

from helpers import assert_members_update_as_alone, evaluate_return, read_csv, stacked, tiny_config, tiny_task

pytestmark = pytest.mark.integration


CPU = SACConfig(device="cpu", hidden_sizes=(16, 16), batch_size=8, buffer_size=1000)


def random_batches(members: int, seed: int, obs_dim: int = 5, act_dim: int = 2, size: int = 8) -> list[Batch]:
    g = torch.Generator().manual_seed(seed)
    return [Batch(torch.randn(size, obs_dim, generator=g), torch.rand(size, act_dim, generator=g) * 2 - 1,
                  torch.randn(size, generator=g), torch.randn(size, obs_dim, generator=g),
                  (torch.rand(size, generator=g) > 0.8).float()) for _ in range(members)]


@pytest.mark.parametrize("learn_alpha", [True, False])
def test_population_updates_as_its_members_would_alone(monkeypatch, learn_alpha):
    """Member k of a population after n updates is the single agent k after the same n updates on the same
    batches: the losses, gradients, per-member Adam (with per-member learning rates) and Polyak step agree.
    The policy noise is set to zero on both sides, so that both draw the same actions."""
    torch.manual_seed(0)
    agents = [SAC(5, 2, dataclasses.replace(CPU, lr=1e-3 * (k + 1), learn_alpha=learn_alpha)) for k in range(3)]
    monkeypatch.setattr(torch, "randn_like", lambda t, **kw: torch.zeros_like(t))
    population, singles = assert_members_update_as_alone(agents, lambda n, k: random_batches(3, seed=n)[k], 4)
    for k, single in enumerate(singles):
        member = copy.deepcopy(agents[k])
        population.copy_member_to(k, member)
        torch.testing.assert_close(member.log_alpha, single.log_alpha, rtol=1e-5, atol=1e-6)
        assert member.num_updates == single.num_updates == 4
        ours, theirs = member.critic_optimizer.state_dict(), single.critic_optimizer.state_dict()
        assert ours["param_groups"][0]["lr"] == pytest.approx(theirs["param_groups"][0]["lr"])
        for i, state in theirs["state"].items():
            assert float(ours["state"][i]["step"]) == float(state["step"]) == 4
            torch.testing.assert_close(ours["state"][i]["exp_avg"], state["exp_avg"], rtol=1e-5, atol=1e-7)
    metrics, reference = population.metrics()[1], singles[1].metrics()
    assert metrics.keys() == reference.keys()
    for key in reference:
        assert metrics[key] == pytest.approx(reference[key], rel=1e-4, abs=1e-6), key


def test_members_explore_independently_and_keep_their_own_weights():
    torch.manual_seed(0)
    agents = [SAC(5, 2, CPU) for _ in range(2)]
    population = Population(agents)
    obs = np.zeros((2, 5), np.float32)
    deterministic = population.act(obs, deterministic=True)
    for k, agent in enumerate(agents):  # member k acts as agent k does
        np.testing.assert_allclose(deterministic[k], agent.act(obs[k], deterministic=True), rtol=1e-6, atol=1e-7)
    same = Population([agents[0], copy.deepcopy(agents[0])])  # identical members still draw their own noise
    actions = same.act(obs)
    assert not np.allclose(actions[0], actions[1])


def member_round_trip(tmp_path) -> tuple[Population, SAC]:
    """A population of two after three updates, and its member 1 saved and loaded whole into a fresh SAC."""
    torch.manual_seed(0)
    agents = [SAC(5, 2, CPU) for _ in range(2)]
    population = Population(agents)
    for n in range(3):
        population.update(stacked(random_batches(2, seed=n)))
    population.copy_member_to(1, agents[1])
    save(tmp_path / "member.pt", agents[1])
    loaded = SAC(5, 2, CPU)
    load(tmp_path / "member.pt", loaded, RESUME)
    return population, loaded


def test_a_member_resumed_from_its_checkpoint_continues_where_it_was(tmp_path):
    """A member written into a SAC, saved and loaded whole into a fresh population member, has the same
    weights, optimizer moments and step counts: checkpoints of members are single-agent checkpoints."""
    population, fresh = member_round_trip(tmp_path)
    other = Population([SAC(5, 2, CPU), fresh])
    for a, b in zip(population.critic_optimizer.exp_avg_sqs, other.critic_optimizer.exp_avg_sqs):
        torch.testing.assert_close(a[2:4], b[2:4])
    assert other.critic_optimizer.steps.tolist() == [0.0, 3.0] and other.num_updates == [0, 3]
    for a, b in zip(population.actor.parameters(), other.actor.parameters()):
        torch.testing.assert_close(a[1], b[1])


def test_members_must_share_their_networks():
    with pytest.raises(ValueError, match="member 1 has other networks or settings"):
        Population([SAC(5, 2, CPU), SAC(5, 2, dataclasses.replace(CPU, hidden_sizes=(8, 8)))])
    with pytest.raises(ValueError, match="member 1 has other networks or settings"):
        Population([SAC(5, 2, CPU), SAC(5, 2, dataclasses.replace(CPU, gamma=0.9))])
    Population([SAC(5, 2, CPU), SAC(5, 2, dataclasses.replace(CPU, lr=1e-3, lr_final=1e-4))])  # may differ


def test_pendulum_is_learned_by_every_member():
    """test_sac.test_learns_pendulum's set-up, as a population of four: 7000 env steps, 6000 updates each.
    Seeds 0-3 reached -140 to -145 each (a single agent: about -140); random actions score -1200 to -1500.
    5000 steps is the edge of learning in this loop: there, seeds 0-3 ended at -654, -372, -141, -141, and
    four single agents stepped alike at -146, -506, -143, -142 (2026-12-24)."""

    members, steps = 4, 7000
    config = SACConfig(gamma=0.99, tau=0.01, lr=1e-3, batch_size=128, buffer_size=steps, hidden_sizes=(64, 64),
                       device="cpu")
    envs = [gym.make("Pendulum-v1") for _ in range(members)]
    agents = []
    for k, env in enumerate(envs):
        torch.manual_seed(k)
        agents.append(SAC.for_spaces(env.observation_space, env.action_space, config))
        env.action_space.seed(k)
    population = Population(agents)
    buffers = [ReplayBuffer(steps, 3, 1, seed=k) for k in range(members)]
    obs = np.stack([env.reset(seed=k)[0] for k, env in enumerate(envs)])
    batch = Batch(torch.empty(members, 128, 3), torch.empty(members, 128, 1), torch.empty(members, 128),
                  torch.empty(members, 128, 3), torch.empty(members, 128))
    for step in range(steps):
        actions = population.act(obs)
        for k, env in enumerate(envs):
            action = env.action_space.sample() if step < config.learning_starts else actions[k]
            next_obs, reward, terminated, truncated, _ = env.step(action)
            buffers[k].add(obs[k], action, reward, next_obs, terminated, truncated)
            obs[k] = env.reset()[0] if terminated or truncated else next_obs
        if step >= config.learning_starts:
            for k, buffer in enumerate(buffers):
                buffer.sample_into(batch, k)
            population.update(batch)
    for k, env in enumerate(envs):
        population.copy_member_to(k, agents[k])
        assert evaluate_return(agents[k], env) > -400.0, f"member {k}"


# --- the training loop ---------------------------------------------------------------------------


def member_configs(seeds=(0, 1), **overrides):
    return [tiny_config(seed=s, **overrides) for s in seeds]


def test_population_run_writes_one_single_run_folder_per_member(tmp_path):
    dirs = [tmp_path / f"seed={s}" for s in (0, 1)]
    summaries = train_population(member_configs(), dirs)
    single = tmp_path / "single"
    train(tiny_config(seed=0), single)
    for run_dir, summary in zip(dirs, summaries):
        assert summary["env_steps"] == 300 and summary["updates"] == 300 - 50 + 1
        assert sorted(p.name for p in run_dir.iterdir()) == sorted(p.name for p in single.iterdir())
        assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == \
            sorted(p.name for p in (single / "checkpoints").iterdir())
        assert [int(r["env_step"]) for r in read_csv(run_dir / "episodes.csv")] == list(range(25, 301, 25))
        agent = SAC(56, 9, tiny_config().agent)
        loaded = load(run_dir / "checkpoints" / "final.pt", agent, RESUME)
        assert loaded.counters["env_steps"] == 300 and agent.num_updates == 251
        assert loaded.extra["config"]["seed"] == int(run_dir.name.split("=")[1])
    first, second = (read_csv(d / "episodes.csv") for d in dirs)
    assert [r["return"] for r in first] != [r["return"] for r in second]  # members are their own seeds
    assert train_population(member_configs(), dirs)[1]["env_steps"] == 300  # finished: nothing to do
    assert train(tiny_config(seed=1), dirs[1])["env_steps"] == 300  # a member's folder is a single run's


def test_a_population_trains_as_with_its_envs_stepped_one_at_a_time(tmp_path, monkeypatch):
    """EnvBatch in the loop changes no number: every member's episodes and final weights are those of the
    same population whose envs step one after another through TriFingerEnv.step, as before EnvBatch."""
    sizes = dataclasses.replace(tiny_task(max_target_step=0.03), stages={s: "size_advanced" for s in STAGE_NAMES})
    configs = member_configs((0, 1, 2), task=sizes)  # the block resized at every reset
    train_population(configs, [tmp_path / f"batched{s}" for s in range(3)])

    def one_at_a_time(self, actions, members):
        return [self.envs[k].step(action) for k, action in zip(members, actions)]

    monkeypatch.setattr(EnvBatch, "step", one_at_a_time)
    train_population(configs, [tmp_path / f"alone{s}" for s in range(3)])
    for s in range(3):
        batched, alone = (read_csv(tmp_path / f"{how}{s}" / "episodes.csv") for how in ("batched", "alone"))
        assert len(batched) == 12
        assert [{k: v for k, v in row.items() if k != "wall_time"} for row in batched] == \
            [{k: v for k, v in row.items() if k != "wall_time"} for row in alone]
        weights = [torch.load(tmp_path / f"{how}{s}" / "checkpoints" / "final.pt", weights_only=True)["parts"]["actor"]
                   for how in ("batched", "alone")]
        for name, value in weights[0].items():
            assert torch.equal(value, weights[1][name]), f"member {s}: actor {name}"


def test_population_resumes_after_sigterm_without_gaps(tmp_path, monkeypatch):
    original = RunLog.progress

    def progress(self, current, *args):
        if current == 150:
            os.kill(os.getpid(), signal.SIGTERM)
        return original(self, current, *args)

    monkeypatch.setattr(RunLog, "progress", progress)
    dirs = [tmp_path / f"seed={s}" for s in (0, 1)]
    with pytest.raises(SystemExit) as stopped:
        train_population(member_configs(), dirs)
    assert stopped.value.code == EXIT_CODE_PREEMPTED
    for d in dirs:
        assert int(read_csv(d / "episodes.csv")[-1]["env_step"]) == 150
        assert load(d / "checkpoints" / "latest.pt", SAC(56, 9, tiny_config().agent), RESUME).counters["env_steps"] == 150
    monkeypatch.undo()
    summaries = train_population(member_configs(), dirs)
    for d, summary in zip(dirs, summaries):
        steps = [int(r["env_step"]) for r in read_csv(d / "episodes.csv")]
        assert steps == list(range(25, 301, 25)) and summary["env_steps"] == 300


def test_a_failing_member_stops_alone_with_its_last_checkpoint(tmp_path, monkeypatch):
    original = Population.metrics

    def metrics(self):
        rows = original(self)
        if rows[1]["updates"] > 120:  # after the checkpoint at env step 100 (updates 51 on)
            rows[1]["critic_loss"] = float("nan")
        return rows

    monkeypatch.setattr(Population, "metrics", metrics)
    dirs = [tmp_path / f"seed={s}" for s in (0, 1, 2)]
    summaries = train_population(member_configs((0, 1, 2)), dirs)
    assert summaries[0]["env_steps"] == summaries[2]["env_steps"] == 300 and summaries[1] is None
    assert not (dirs[1] / "summary.json").exists()
    kept = load(dirs[1] / "checkpoints" / "latest.pt", SAC(56, 9, tiny_config().agent), RESUME)
    assert kept.counters["env_steps"] == 100
    assert "member seed=1 stopped: non-finite ['critic_loss']" in (dirs[1] / "train.log").read_text()


def test_a_physics_blow_up_stops_only_its_member(tmp_path, monkeypatch):
    original = TriFingerEnv._check_physics  # what every env step runs, alone or in an EnvBatch
    calls = {"n": 0}

    def check_physics(self):
        calls["n"] += 1
        if calls["n"] == 2 * 120 + 2:  # member 1 (of 2) at env step 121
            raise PhysicsError("simulated instability")
        return original(self)

    monkeypatch.setattr(TriFingerEnv, "_check_physics", check_physics)
    dirs = [tmp_path / f"seed={s}" for s in (0, 1)]
    summaries = train_population(member_configs(eval=EvalConfig(every=0, episodes=1)), dirs)
    assert summaries[0]["env_steps"] == 300 and summaries[1] is None
    assert "physics blow-up at env step 120: simulated instability" in (dirs[1] / "train.log").read_text()


def test_members_must_step_in_lockstep(tmp_path):
    configs = member_configs()
    configs[1] = dataclasses.replace(configs[1], agent=dataclasses.replace(configs[1].agent, batch_size=16))
    with pytest.raises(ValueError, match=r"member 1 \(seed=1\) differs from member 0 in \['agent.batch_size'\]"):
        train_population(configs, [tmp_path / "a", tmp_path / "b"])
    assert not (tmp_path / "a").exists()


def test_a_member_written_into_a_sac_keeps_training_as_in_the_population(tmp_path, monkeypatch):
    """After copy_member_to (and a checkpoint round trip) the one-agent SAC's next update, through torch's
    fused Adam, is the population's: its optimizer moments are laid out as its parameters are."""
    monkeypatch.setattr(torch, "randn_like", lambda t, **kw: torch.zeros_like(t))
    population, single = member_round_trip(tmp_path)
    batches = random_batches(2, seed=10)
    population.update(stacked(batches))
    single.update(batches[1])
    after = SAC(5, 2, CPU)
    population.copy_member_to(1, after)
    for a, b in zip([*single.actor.parameters(), *single.critic.parameters()],
                    [*after.actor.parameters(), *after.critic.parameters()]):
        torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_a_diverged_members_nan_actions_stop_it_alone(tmp_path, monkeypatch):
    original = Population.act
    calls = {"n": 0}

    def act(self, obs, deterministic=False):
        actions = original(self, obs, deterministic)
        calls["n"] += 1
        if calls["n"] > 120 and not deterministic:
            actions[0] = np.nan
        return actions

    monkeypatch.setattr(Population, "act", act)
    dirs = [tmp_path / f"seed={s}" for s in (0, 1)]
    summaries = train_population(member_configs(), dirs)
    assert summaries[0] is None and summaries[1]["env_steps"] == 300
    assert "non-finite action at env step 120" in (dirs[0] / "train.log").read_text()
