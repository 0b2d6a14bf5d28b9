"""What each transfer setting loads and carries (optimizer state, temperature, replay buffer), the critic
warm-up's frozen actor, the reward relabelling of a source's buffer, the zero-shot evaluation and stop_at."""

import dataclasses

import numpy as np
import pytest
import torch

from trifinger_mj.agent import SAC, ReplayBuffer, load
from trifinger_mj.agent.population import Population
from trifinger_mj.agent.replay import MixedReplay
from trifinger_mj.config import changed_settings, config_to_dict
from trifinger_mj.env import TriFingerEnv
from trifinger_mj.evaluation import EvalConfig
from trifinger_mj.scripted import ScriptedPush
from trifinger_mj.task import GraspTask, reward_from_observations
from trifinger_mj.training import Run, train
from trifinger_mj.transfer import TransferConfig, apply_transfer, transfer_parts

from helpers import TINY_AGENT, composed, crash_at, read_csv, tiny_config, tiny_task, update_alike

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """A tiny fixed-push run with its replay buffer saved."""
    folder = tmp_path_factory.mktemp("source")
    train(tiny_config(save_replay=True), folder)
    return folder


def _fresh_agent(seed=5, agent=TINY_AGENT):
    torch.manual_seed(seed)
    env = tiny_task("goal").make_env("advanced")
    return SAC.for_spaces(env.observation_space, env.action_space, agent)


def _source_agent(source):
    agent = _fresh_agent(seed=99)
    load(source / "checkpoints" / "final.pt", agent, ("actor", "critic", "critic_target", "log_alpha",
                                                      "actor_optimizer", "critic_optimizer", "alpha_optimizer"))
    return agent


def test_parts_each_setting_loads():
    assert transfer_parts(TransferConfig("whole", "s"), True) == ("actor", "critic", "critic_target", "log_alpha")
    assert transfer_parts(TransferConfig("whole", "s", optimizer=True), True) == (
        "actor", "critic", "critic_target", "log_alpha", "actor_optimizer", "critic_optimizer", "alpha_optimizer")
    assert transfer_parts(TransferConfig("whole", "s", temperature="fresh"), True) == ("actor", "critic", "critic_target")
    assert transfer_parts(TransferConfig("policy", "s"), True) == ("actor",)
    assert transfer_parts(TransferConfig("policy", "s", temperature="source", optimizer=True), True) == (
        "actor", "log_alpha", "actor_optimizer", "alpha_optimizer")
    assert transfer_parts(TransferConfig("whole", "s", temperature="source"), False) == ("actor", "critic", "critic_target")


def test_optimizer_state_comes_along_only_when_asked(source):
    reference = _source_agent(source)
    plain = _fresh_agent()
    apply_transfer(plain, TransferConfig("whole", str(source)))
    assert not plain.critic_optimizer.state  # fresh Adam: no moments yet
    carried = _fresh_agent()
    apply_transfer(carried, TransferConfig("whole", str(source), optimizer=True))
    for optimizer in ("actor_optimizer", "critic_optimizer", "alpha_optimizer"):
        mine, theirs = getattr(carried, optimizer).state_dict(), getattr(reference, optimizer).state_dict()
        assert mine["state"].keys() == theirs["state"].keys() and mine["state"]
        for k in mine["state"]:
            torch.testing.assert_close(mine["state"][k]["exp_avg"], theirs["state"][k]["exp_avg"])
            assert mine["state"][k]["step"] == theirs["state"][k]["step"]
        assert mine["param_groups"][0]["lr"] == carried.config.lr  # the run's own learning rate


def test_policy_transfer_with_the_source_temperature(source):
    reference = _source_agent(source)
    agent = _fresh_agent()
    apply_transfer(agent, TransferConfig("policy", str(source), temperature="source"))
    torch.testing.assert_close(agent.log_alpha, reference.log_alpha)
    fresh = _fresh_agent()
    apply_transfer(fresh, TransferConfig("policy", str(source)))
    assert fresh.log_alpha.item() == pytest.approx(np.log(TINY_AGENT.alpha))


def _batch(agent, n=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    from trifinger_mj.agent.replay import Batch
    return Batch(torch.randn(n, agent.obs_dim, generator=g), torch.rand(n, agent.act_dim, generator=g) * 2 - 1,
                 torch.randn(n, generator=g), torch.randn(n, agent.obs_dim, generator=g), torch.zeros(n))


def test_a_frozen_actor_keeps_its_weights_and_adam_state_while_the_critic_learns():
    agent = _fresh_agent()
    agent.update(_batch(agent))  # Adam state exists
    actor = [p.detach().clone() for p in agent.actor.parameters()]
    alpha, critic = agent.log_alpha.item(), [p.detach().clone() for p in agent.critic.parameters()]
    actor_state = {k: v["exp_avg"].clone() for k, v in agent.actor_optimizer.state_dict()["state"].items()}
    agent.set_actor_frozen(True)
    for seed in range(3):
        agent.update(_batch(agent, seed=seed + 1))
    for a, b in zip(agent.actor.parameters(), actor):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert agent.log_alpha.item() == alpha
    assert all(not torch.equal(a, b) for a, b in zip(agent.critic.parameters(), critic))
    for k, v in agent.actor_optimizer.state_dict()["state"].items():
        torch.testing.assert_close(v["exp_avg"], actor_state[k], rtol=0, atol=0)
    assert np.isfinite(agent.metrics()["actor_loss"])  # still measured
    agent.set_actor_frozen(False)
    agent.update(_batch(agent, seed=9))
    assert any(not torch.equal(a, b) for a, b in zip(agent.actor.parameters(), actor))


def test_a_frozen_population_keeps_every_actor():
    population = Population([_fresh_agent(1), _fresh_agent(2)])
    actor = [p.detach().clone() for p in population.actor.parameters()]
    critic = [p.detach().clone() for p in population.critic.parameters()]
    batch = _batch(_fresh_agent(), n=8)
    stacked = type(batch)(*(torch.stack([t, t]) for t in batch))
    population.set_actor_frozen(True)
    population.update(stacked)
    for a, b in zip(population.actor.parameters(), actor):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert all(not torch.equal(a, b) for a, b in zip(population.critic.parameters(), critic))


def _filled(n, value, obs_dim=3, act_dim=2, seed=0):
    buffer = ReplayBuffer(n, obs_dim, act_dim, seed=seed)
    for _ in range(n):
        buffer.add(np.full(obs_dim, value, np.float32), np.zeros(act_dim, np.float32), value,
                   np.zeros(obs_dim, np.float32), False, False)
    return buffer


def test_mixed_replay_draws_its_share_from_each_buffer():
    online, offline = _filled(10, 1.0), _filled(30, 2.0, seed=1)
    batch = MixedReplay(online, offline, 0.25).sample(8)
    assert sorted(batch.rewards.tolist()) == [1.0] * 6 + [2.0] * 2
    uniform = MixedReplay(online, offline, None)
    assert uniform.offline_count(8) == 6  # 30 of 40 transitions
    rows = type(batch)(*(torch.zeros(2, 8, *t.shape[1:]) for t in batch))
    uniform.sample_into(rows, 1)
    assert rows.rewards[1].tolist() == [2.0] * 6 + [1.0] * 2 and rows.rewards[0].eq(0).all()
    assert MixedReplay(_filled(1, 1.0), offline, 0.5).offline_count(8) == 4
    empty = ReplayBuffer(4, 3, 2)
    assert MixedReplay(empty, offline, 0.5).offline_count(8) == 8  # nothing of its own yet
    with pytest.raises(ValueError, match="fraction=1.0 is invalid"):
        MixedReplay(online, offline, 1.0)


@pytest.mark.parametrize("task", ["push", "grasp"])
def test_rewards_recomputed_from_observations_equal_the_env_rewards(task):
    # A scripted push reaches the goal, so the success term is exercised as well as the distances.
    env = TriFingerEnv(task=task, intervention_space="paper", episode_seconds=3.0, distribution="paper_fixed")
    policy = ScriptedPush(env, speed=0.1)
    obs, _ = env.reset(seed=20_000)
    observations, next_observations, rewards, done = [], [], [], False
    while not done:
        next_obs, reward, _, done, info = env.step(policy(obs))
        observations.append(obs), next_observations.append(next_obs), rewards.append(reward)
        obs = next_obs
    if task == "push":
        assert info["fractional_success"] > 0.5
    got = env.rewards_of(np.array(observations), np.array(next_observations))
    np.testing.assert_allclose(got, rewards, atol=2e-6)
    # Relabelling with the other task's reward gives that task's rewards, not these.
    other = TriFingerEnv(task="push" if task == "grasp" else "grasp", intervention_space="paper").task
    assert isinstance(other, GraspTask) != isinstance(env.task, GraspTask)
    assert not np.allclose(reward_from_observations(other, env._observer, np.array(observations),
                                                    np.array(next_observations), env.dt), rewards)


def test_a_run_samples_the_source_buffer_relabelled_and_resumes_it(source, tmp_path, monkeypatch):
    grasp = tiny_config(task=tiny_task("grasp", task="grasp", reward=None), save_replay=True)
    train(grasp, tmp_path / "grasp")
    transfer = TransferConfig("whole", str(tmp_path / "grasp"), replay=True, zero_shot_episodes=2)
    run = Run(tiny_config(task=tiny_task("goal"), transfer=transfer), tmp_path / "push")
    run.run_dir.mkdir()
    run.start()
    offline = run.sampler.offline
    source_state = torch.load(tmp_path / "grasp" / "checkpoints" / "replay.pt", weights_only=True)
    assert len(offline) == 300 and torch.equal(offline.obs, source_state["obs"])
    expected = run.env.rewards_of(source_state["obs"].numpy(), source_state["next_obs"].numpy())
    np.testing.assert_allclose(offline.rewards.numpy(), expected, rtol=1e-5, atol=1e-6)  # the push's reward now
    assert not np.allclose(offline.rewards.numpy(), source_state["rewards"].numpy())
    run.close()
    # A whole run: it finishes and records the zero-shot evaluation, written at env step 0 too.
    summary = train(tiny_config(task=tiny_task("goal"), transfer=transfer), tmp_path / "whole")
    assert summary["transfer"]["zero_shot"]["episodes"] == 2
    assert read_csv(tmp_path / "whole" / "evaluations.csv")[0]["env_step"] == "0"


def _record_frozen(monkeypatch, learner) -> list[bool]:
    """Whether the actor was frozen at each update of `learner` (SAC or Population), in order."""
    frozen_at, original = [], learner.update

    def update(self, batch):
        frozen_at.append(self.actor_frozen)
        original(self, batch)

    monkeypatch.setattr(learner, "update", update)
    return frozen_at


def test_the_critic_warms_up_with_the_actor_frozen_in_a_run(source, tmp_path, monkeypatch):
    frozen_at = _record_frozen(monkeypatch, SAC)
    config = tiny_config(task=tiny_task("goal"), transfer=TransferConfig("policy", str(source), critic_warmup=100,
                                                                         zero_shot_episodes=0))
    train(config, tmp_path / "run")
    # Updates start at learning_starts (50); the first 100 env steps of them train the critic alone.
    assert frozen_at[:100] == [True] * 100 and not any(frozen_at[100:]) and len(frozen_at) == 251
    frozen_at.clear()
    pretrain = dataclasses.replace(config, transfer=TransferConfig("policy", str(source), critic_pretrain=40,
                                                                   zero_shot_episodes=0))
    train(pretrain, tmp_path / "pretrain")
    # 40 critic-only updates at once at the first update point, then the regular ones with the actor.
    assert frozen_at == [True] * 40 + [False] * 251


def test_a_population_pretrains_its_critics_once(source, tmp_path, monkeypatch):
    from trifinger_mj.population_training import train_population
    frozen_at = _record_frozen(monkeypatch, Population)
    configs = [tiny_config(seed=k, total_steps=100, task=tiny_task("goal"),
                           transfer=TransferConfig("policy", str(source), critic_pretrain=30, critic_warmup=20,
                                                   zero_shot_episodes=0)) for k in (0, 1)]
    train_population(configs, [tmp_path / "a", tmp_path / "b"])
    assert frozen_at == [True] * 30 + [True] * 20 + [False] * 31


def test_a_missing_source_buffer_is_a_clear_error(tmp_path):
    train(tiny_config(save_replay=False), tmp_path / "nobuffer")
    with pytest.raises(ValueError, match=r"transfer.replay=true needs the source run's replay buffer, .*replay.pt"):
        train(tiny_config(transfer=TransferConfig("whole", str(tmp_path / "nobuffer"), replay=True)), tmp_path / "t")
    assert not (tmp_path / "t" / "episodes.csv").exists()


def test_stop_at_ends_the_run_when_a_confirmation_holds(tmp_path, monkeypatch):
    scores = iter([0.95, 0.5, 0.95, 0.96])  # eval, its confirmation (fails), eval, confirmation (holds)

    def evaluate_agent(run, episodes, seed):
        return {"episodes": float(episodes), "fractional_success_mean": next(scores), "fractional_success_std": 0.0,
                "success_mean": 1.0, "return_mean": 0.0, "mean_fractional_success_mean": 0.0, "iou_mean": 0.0}

    monkeypatch.setattr(Run, "_evaluate_agent", evaluate_agent)
    config = tiny_config(eval=EvalConfig(every=100, episodes=2), stop_at=0.9, stop_episodes=7, total_steps=1000)
    summary = train(config, tmp_path)
    assert summary["env_steps"] == 200 and summary["stopped"]["env_step"] == 200
    assert summary["stopped"]["confirm"]["episodes"] == 7 and summary["stopped"]["confirm_seed"] == 15_000
    assert train(config, tmp_path)["env_steps"] == 200  # stopped is finished: nothing to do on a rerun
    monkeypatch.undo()
    # Without the rule (or with a higher one) the same folder goes on to total_steps.
    assert train(dataclasses.replace(config, stop_at=None), tmp_path)["env_steps"] == 1000
    with pytest.raises(ValueError, match="stop_at=0.9 is checked at the evaluations"):
        tiny_config(stop_at=0.9)


def test_a_resumed_run_checkpoints_on_schedule(tmp_path):
    train(tiny_config(total_steps=200), tmp_path)
    latest = torch.load(tmp_path / "checkpoints" / "latest.pt", weights_only=True)
    assert latest["extra"]["loop"]["last_checkpoint"] == 200  # the step it was written at, not the one before


def test_settings_saved_before_a_field_existed_count_as_its_default():
    saved = config_to_dict(tiny_config())
    for key in ("optimizer", "critic_warmup", "replay", "replay_fraction", "zero_shot_episodes", "temperature"):
        del saved["transfer"][key]
    assert changed_settings(saved, config_to_dict(tiny_config())) == []
    assert changed_settings(saved, config_to_dict(tiny_config(transfer=TransferConfig(critic_warmup=5)))) == [
        "transfer.critic_warmup: 0 -> 5"]


def test_the_anchor_schedule_is_a_change_only_where_there_is_an_anchor():
    held = dict(mode="policy", source="s", anchor_steps=10000, anchor_final=0.1, anchor_fade_steps=90000,
                anchor_holds_temperature=True)
    learned = {**held, "anchor_holds_temperature": False}
    unanchored = [config_to_dict(tiny_config(transfer=TransferConfig(actor_anchor=0.0, **kw))) for kw in (held, learned)]
    assert changed_settings(*unanchored) == []  # without an anchor neither setting does anything
    anchored = [config_to_dict(tiny_config(transfer=TransferConfig(actor_anchor=1.0, **kw))) for kw in (held, learned)]
    assert changed_settings(*anchored) == ["transfer.anchor_holds_temperature: True -> False"]
    assert changed_settings(unanchored[0], anchored[1]) == [
        "transfer.actor_anchor: 0.0 -> 1.0", "transfer.anchor_holds_temperature: True -> False"]


def test_bad_transfer_settings_name_the_value():
    with pytest.raises(ValueError, match="transfer.replay_fraction"):
        TransferConfig("whole", "s", replay=True, replay_fraction=1.5)
    with pytest.raises(ValueError, match="transfer.temperature"):
        TransferConfig("whole", "s", temperature="warm")
    with pytest.raises(ValueError, match="transfer.critic_warmup"):
        TransferConfig("policy", "s", critic_warmup=-1)


def test_grasp_measures_on_scripted_states():
    env = TriFingerEnv(task="grasp", intervention_space="paper", episode_seconds=1.0)
    env.reset(seed=0)
    sim, start = env.sim, env.sim.block_position.copy()
    assert env.task.measures(sim) == {"tips_on_block": 0.0, "block_lift": pytest.approx(0.0, abs=1e-9),
                                      "block_displacement": 0.0}
    # The block beside fingertip 0, its face 1 cm from the tip's centre, raised off the table.
    half = 0.5 * sim.block_size[0]
    tip = sim.fingertip_positions[0].copy()
    sim.set_block_pose(tip + [half + 0.01, 0.0, 0.0], np.array([1.0, 0.0, 0.0, 0.0]))
    sim.forward()
    measures = env.task.measures(sim)
    assert measures["tips_on_block"] == 1.0
    assert measures["block_lift"] == pytest.approx(tip[2] - half - 0.011, abs=1e-9)
    assert measures["block_displacement"] == pytest.approx(np.linalg.norm(tip + [half + 0.01, 0, 0] - start))
    sim.set_block_pose(tip + [half + 0.02, 0.0, 0.0], np.array([1.0, 0.0, 0.0, 0.0]))  # 2 cm: not touching
    sim.forward()
    assert env.task.measures(sim)["tips_on_block"] == 0.0


def test_grasp_evaluation_reports_its_measures():
    from trifinger_mj.evaluation import run_episodes, summarize
    env = TriFingerEnv(task="grasp", intervention_space="paper", episode_seconds=0.4)
    summary = summarize(run_episodes(lambda obs: np.zeros(9, np.float32), env, 2, seed=0))
    assert summary["grasp_success_mean"] == 0.0 and summary["tips_on_block_mean"] == 0.0  # resting fingers
    assert summary["lift_seconds_mean"] == 0.0 and summary["block_displacement_mean"] < 1e-3
    push = summarize(run_episodes(lambda obs: np.zeros(9, np.float32), TriFingerEnv(episode_seconds=0.4), 1, seed=0))
    assert "grasp_success_mean" not in push


def test_a_grasp_run_logs_its_measures_in_evaluations_csv(tmp_path):
    config = tiny_config(task=tiny_task("grasp", task="grasp", reward=None), eval=EvalConfig(every=100, episodes=1),
                         total_steps=200, save_replay=False)
    train(config, tmp_path)
    rows = read_csv(tmp_path / "evaluations.csv")
    assert len(rows) == 2 and float(rows[0]["tips_on_block_mean"]) >= 0 and "grasp_success_std" in rows[0]


def test_stop_metric_is_checked_against_the_task():
    with pytest.raises(ValueError, match="stop_metric='grasp_success_mean' is measured on the grasp task only"):
        tiny_config(eval=EvalConfig(every=100), stop_at=0.5, stop_metric="grasp_success_mean")
    with pytest.raises(ValueError, match="stop_metric"):
        tiny_config(stop_metric="return_mean")
    tiny_config(task=tiny_task("grasp", task="grasp", reward=None), eval=EvalConfig(every=100), stop_at=0.5,
                stop_metric="grasp_success_mean")


# mid-episode ends, wrapped or not; and runs that ended with an episode (the window empty), as a study's do
@pytest.mark.parametrize("capacity, steps", [(1000, 230), (100, 230), (100, 237), (1000, 250), (250, 250), (100, 250)])
def test_n_step_returns_are_relabelled_from_the_observations(capacity, steps):
    """A 3-step buffer filled under one reward and relabelled with another equals one filled under the other
    from the start: over episode ends, a ring that wrapped, a run that stopped mid-episode and one that stopped
    at an episode's end."""
    rng = np.random.default_rng(3)
    transitions, obs = [], rng.normal(size=4).astype(np.float32)
    for t in range(steps):  # 25-step episodes, each from a fresh first observation
        nxt = rng.normal(size=4).astype(np.float32)
        transitions.append((obs, nxt, (t + 1) % 25 == 0))
        obs = rng.normal(size=4).astype(np.float32) if transitions[-1][2] else nxt

    def paid_a(o, n):
        return (o[..., 0] - n[..., 1]).astype(np.float32)

    def paid_b(o, n):
        return (np.abs(n - o).sum(-1) * 2.0).astype(np.float32)

    buffers = {}
    for name, reward in (("a", paid_a), ("b", paid_b)):
        buffer = ReplayBuffer(capacity, 4, 2, seed=0, n_step=3, gamma=0.9)
        for o, nxt, truncated in transitions:
            buffer.add(o, np.zeros(2, np.float32), reward(o, nxt), nxt, False, truncated)
        buffers[name] = buffer.state_dict()
    from trifinger_mj.transfer import relabel_n_step

    got = relabel_n_step(buffers["a"], paid_b)
    np.testing.assert_allclose(got, buffers["b"]["rewards"].numpy(), rtol=1e-5, atol=1e-5)
    assert not np.allclose(got, buffers["a"]["rewards"].numpy())
    shuffled = dict(buffers["a"], obs=buffers["a"]["obs"].flip(0))  # rows out of their episodes' order
    with pytest.raises(ValueError, match="not in the order"):
        relabel_n_step(shuffled, paid_b)


def test_a_run_relabels_an_n_step_grasp_source_for_the_push(tmp_path):
    """Across tasks with 3-step returns: the grasp source's rows, stored episode after episode with resets
    between, are relabelled with the push's reward in a real run."""
    agent = dataclasses.replace(TINY_AGENT, n_step=3)
    train(tiny_config(task=tiny_task("grasp", task="grasp", reward=None), agent=agent, save_replay=True,
                      total_steps=260), tmp_path / "grasp")  # stops mid-episode: rows wait in the window
    transfer = TransferConfig("whole", str(tmp_path / "grasp"), replay=True)
    run = Run(tiny_config(task=tiny_task("goal"), agent=agent, transfer=transfer), tmp_path / "push")
    run.run_dir.mkdir()
    run.start()
    state = torch.load(tmp_path / "grasp" / "checkpoints" / "replay.pt", weights_only=True)
    assert state["n_step"] == 3 and len(state["window"]["obs"])
    from trifinger_mj.transfer import relabel_n_step

    np.testing.assert_allclose(run.sampler.offline.rewards.numpy(), relabel_n_step(state, run.env.rewards_of),
                               rtol=1e-5, atol=1e-5)
    assert not np.allclose(run.sampler.offline.rewards.numpy(), state["rewards"].numpy())
    run.close()


# --- the anchor (transfer.actor_anchor) --------------------------------------------------------------


def test_anchor_kl_is_the_gaussians_kl():
    from trifinger_mj.agent.sac import anchor_kl
    g = torch.Generator().manual_seed(0)
    mean, log_std, a_mean, a_log_std = (torch.randn(3, 5, 4, generator=g) * 0.5 for _ in range(4))
    expected = torch.distributions.kl_divergence(torch.distributions.Normal(a_mean, a_log_std.exp()),
                                                 torch.distributions.Normal(mean, log_std.exp())).sum(-1).mean(-1)
    torch.testing.assert_close(anchor_kl(mean, log_std, a_mean, a_log_std), expected)
    assert anchor_kl(mean, log_std, mean, log_std).abs().max() < 1e-6


def test_an_anchor_at_weight_0_changes_nothing_and_a_heavy_one_pulls_the_actor_to_it():
    from trifinger_mj.agent.sac import anchor_kl
    free, idle, held = _fresh_agent(), _fresh_agent(), _fresh_agent()
    target = _fresh_agent(seed=42).actor  # another policy to be held near
    idle.set_anchor(target)
    held.set_anchor(target)
    held.set_anchor_weight(100.0)
    update_alike([free, idle, held], [_batch(free, seed=s) for s in range(300)])
    obs = _batch(free, n=256, seed=1000).obs
    with torch.no_grad():
        kl = lambda actor: anchor_kl(*actor(obs), *target(obs)).item()
        assert kl(held.actor) < 0.25 * kl(_fresh_agent().actor) and kl(held.actor) < 0.25 * kl(free.actor)


def test_an_anchor_that_holds_the_temperature_leaves_it_until_it_lets_go():
    batches = [_batch(_fresh_agent(), seed=s) for s in range(30)]
    for holds in (False, True):
        agent = _fresh_agent()
        agent.set_anchor(_fresh_agent(seed=42).actor, holds_temperature=holds)
        agent.set_anchor_weight(1.0)
        start_alpha, start_actor = agent.log_alpha.item(), next(agent.actor.parameters()).detach().clone()
        for b in batches:
            agent.update(b)
        assert not torch.equal(next(agent.actor.parameters()), start_actor)  # the actor learns either way
        assert (agent.log_alpha.item() == start_alpha) is holds
        agent.set_anchor(None)  # let go: the temperature learns again
        for b in batches[:5]:
            agent.update(b)
        assert agent.log_alpha.item() != start_alpha
    agents = [_fresh_agent(1), _fresh_agent(2)]
    for agent in agents:
        agent.set_anchor(_fresh_agent(seed=42).actor, holds_temperature=True)
    population = Population(agents)
    population.set_anchor_weights([1.0, 1.0])
    stacked = type(batches[0])(*(torch.stack([b, b]) for b in batches[0]))
    start = population.log_alpha.detach().clone()
    for _ in range(3):
        population.update(stacked)
    torch.testing.assert_close(population.log_alpha.detach(), start, rtol=0, atol=0)
    population.set_anchors([None, None])  # let go: both temperatures learn
    population.update(stacked)
    assert (population.log_alpha.detach() != start).all()
    agents[1].set_anchor(agents[1].anchor, holds_temperature=False)
    with pytest.raises(ValueError, match="anchor_holds_temperature"):
        Population(agents)
    with pytest.raises(ValueError, match="transfer.anchor_holds_temperature"):
        TransferConfig("policy", "s", actor_anchor=1.0, anchor_steps=10, anchor_holds_temperature="yes")


def test_a_population_anchors_each_member_to_its_own_actor():
    agents = [_fresh_agent(1), _fresh_agent(2)]
    for agent, weight in zip(agents, (0.5, 2.0)):
        agent.set_anchor(_fresh_agent(agent.config.hidden_sizes[0] + 7).actor)  # another actor than its own
        agent.set_anchor_weight(weight)
    population = Population(agents)
    population.set_anchor_weights([0.5, 2.0])
    batches = [_batch(agents[0], n=8, seed=s) for s in range(2)]
    stacked = type(batches[0])(*(torch.stack(ts) for ts in zip(*batches)))
    torch.manual_seed(3)
    population.update(stacked)
    for k, agent in enumerate(agents):
        torch.manual_seed(3)
        # The population draws both members' noise at once: replay member k's share of it.
        noise = torch.randn(2, 8, agent.act_dim), torch.randn(2, 8, agent.act_dim)
        draws = iter([noise[0][k], noise[1][k]])
        original = torch.randn_like
        torch.randn_like = lambda t, **kw: next(draws)
        try:
            agent.update(batches[k])
        finally:
            torch.randn_like = original
        single = torch.cat([p.detach().flatten() for p in agent.actor.parameters()])
        member = population.copy_member_to(k, copy := _fresh_agent(9)) or copy
        batched = torch.cat([p.detach().flatten() for p in member.actor.parameters()])
        torch.testing.assert_close(batched, single, rtol=1e-4, atol=1e-5)


def _record_anchor(monkeypatch, learner) -> list:
    """The anchor weight(s) at each update of `learner` (SAC or Population); None where it had no anchor."""
    weights, original = [], learner.update

    def update(self, batch):
        weights.append(None if self.anchor is None else self.anchor_weight.tolist())
        original(self, batch)

    monkeypatch.setattr(learner, "update", update)
    return weights


def test_the_anchor_holds_through_the_warm_up_then_lets_go_over_anchor_steps(source, tmp_path, monkeypatch):
    weights = _record_anchor(monkeypatch, SAC)
    transfer = TransferConfig("policy", str(source), critic_warmup=50, actor_anchor=2.0, anchor_steps=100,
                              zero_shot_episodes=0)
    train(tiny_config(task=tiny_task("goal"), transfer=transfer), tmp_path / "run")
    # Updates from env step 50 on (one each); the actor is frozen to step 100, then the weight falls to 0 at 200
    # and the anchor is dropped.
    steps = list(range(50, 301))
    expected = [2.0 * min(1.0, max(0.0, 1 - (t - 100) / 100)) for t in steps]
    got = dict(zip(steps, weights))
    assert all(got[t] == pytest.approx(w) for t, w in zip(steps, expected) if t < 200)
    assert all(got[t] is None for t in steps if t >= 200)


def test_a_resumed_anchored_run_holds_to_the_source_actor(source, tmp_path, monkeypatch):
    transfer = TransferConfig("policy", str(source), actor_anchor=1.0, anchor_steps=1000, zero_shot_episodes=0,
                              anchor_holds_temperature=True)
    config = tiny_config(task=tiny_task("goal"), transfer=transfer)
    crash_at(monkeypatch, 150, config, tmp_path)  # its checkpoint at 100 holds a moved actor
    run = Run(config, tmp_path)
    run.start()
    assert run.agent.anchor_holds_temperature  # the resumed anchor holds the temperature as the first did
    reference = _source_agent(source)
    for a, b in zip(run.agent.anchor.parameters(), reference.actor.parameters()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert any(not torch.equal(a, b) for a, b in zip(run.agent.actor.parameters(), reference.actor.parameters()))
    run.close()


def test_a_population_lets_its_anchors_go_together(source, tmp_path, monkeypatch):
    from trifinger_mj.population_training import train_population
    weights = _record_anchor(monkeypatch, Population)
    configs = [tiny_config(seed=k, total_steps=150, task=tiny_task("goal"),
                           transfer=TransferConfig("policy", str(source), actor_anchor=a, anchor_steps=50,
                                                   zero_shot_episodes=0)) for k, a in ((0, 1.0), (1, 3.0))]
    train_population(configs, [tmp_path / "a", tmp_path / "b"])
    assert weights[0] == pytest.approx([1.0, 3.0]) and weights[25] == pytest.approx([0.5, 1.5])
    assert weights[-1] is None and weights.count(None) == 101 - 50
    unanchored = dataclasses.replace(configs[1], transfer=TransferConfig("policy", str(source), zero_shot_episodes=0))
    with pytest.raises(ValueError, match="transfer.actor_anchor"):
        train_population([configs[0], unanchored], [tmp_path / "c", tmp_path / "d"])


def test_a_population_holds_its_temperatures_until_the_anchors_let_go(source, tmp_path, monkeypatch):
    from trifinger_mj.population_training import train_population
    alphas, original = [], Population.update

    def update(self, batch):
        alphas.append((self.anchor is not None, self.log_alpha.detach().clone()))
        original(self, batch)

    monkeypatch.setattr(Population, "update", update)
    transfer = TransferConfig("policy", str(source), actor_anchor=1.0, anchor_steps=50, zero_shot_episodes=0,
                              anchor_holds_temperature=True)
    configs = [tiny_config(seed=k, total_steps=150, task=tiny_task("goal"), transfer=transfer) for k in (0, 1)]
    train_population(configs, [tmp_path / "a", tmp_path / "b"])
    held = [alpha for anchored, alpha in alphas if anchored]
    free = [alpha for anchored, alpha in alphas if not anchored]
    assert len(held) == 50 and all(torch.equal(alpha, held[0]) for alpha in held)
    assert torch.equal(free[0], held[0]) and (free[-1] != held[0]).all()
    other = dataclasses.replace(configs[1], transfer=dataclasses.replace(transfer, anchor_steps=80))
    with pytest.raises(ValueError, match="anchor_fade_steps"):  # a shared temperature hold needs one schedule
        train_population([configs[0], other], [tmp_path / "c", tmp_path / "d"])


def test_bad_anchor_settings_name_the_value():
    with pytest.raises(ValueError, match="transfer.actor_anchor"):
        TransferConfig("policy", "s", actor_anchor=-1.0, anchor_steps=10)
    with pytest.raises(ValueError, match="transfer.anchor_steps > 0"):
        TransferConfig("policy", "s", actor_anchor=1.0)
    with pytest.raises(ValueError, match="transfer.mode is 'none'"):
        TransferConfig(actor_anchor=1.0, anchor_steps=10)


def test_an_anchor_with_a_floor_keeps_its_final_weight(source, tmp_path, monkeypatch):
    weights = _record_anchor(monkeypatch, SAC)
    transfer = TransferConfig("policy", str(source), actor_anchor=1.0, anchor_steps=100, anchor_final=0.25,
                              zero_shot_episodes=0)
    train(tiny_config(task=tiny_task("goal"), transfer=transfer), tmp_path / "run")
    got = dict(zip(range(50, 301), weights))  # released at learning_starts (50)
    assert got[50] == pytest.approx(1.0) and got[100] == pytest.approx(0.625)
    assert all(got[t] == pytest.approx(0.25) for t in range(150, 301))
    with pytest.raises(ValueError, match="transfer.anchor_final"):
        TransferConfig("policy", "s", actor_anchor=1.0, anchor_steps=10, anchor_final=2.0)
    # transfer.actor_anchor=0 over a preset's anchor: no anchor, its schedule unused
    TransferConfig("policy", "s", actor_anchor=0.0, anchor_steps=10000, anchor_final=0.1)


def test_an_anchor_floor_fades_to_zero_over_anchor_fade_steps(source, tmp_path, monkeypatch):
    weights = _record_anchor(monkeypatch, SAC)
    transfer = TransferConfig("policy", str(source), actor_anchor=1.0, anchor_steps=100, anchor_final=0.25,
                              anchor_fade_steps=80, zero_shot_episodes=0)
    train(tiny_config(task=tiny_task("goal"), transfer=transfer), tmp_path / "run")
    got = dict(zip(range(50, 301), weights))  # released at learning_starts (50): floor at 150, 0 at 230
    assert got[100] == pytest.approx(0.625) and got[150] == pytest.approx(0.25)
    assert got[190] == pytest.approx(0.125) and got[229] == pytest.approx(0.25 / 80)
    assert all(got[t] is None for t in range(230, 301))  # let go: the anchor is dropped
    with pytest.raises(ValueError, match="transfer.anchor_fade_steps"):
        TransferConfig("policy", "s", actor_anchor=1.0, anchor_steps=10, anchor_final=0.1, anchor_fade_steps=-5)
    with pytest.raises(ValueError, match="anchor_fade_steps=50 fades transfer.anchor_final, which is 0"):
        TransferConfig("policy", "s", actor_anchor=1.0, anchor_steps=10, anchor_fade_steps=50)


def test_a_run_whose_anchor_holds_the_temperature_learns_it_once_the_anchor_lets_go(source, tmp_path, monkeypatch):
    alphas, original = [], SAC.update

    def update(self, batch):
        alphas.append((self.anchor is not None, self.log_alpha.item()))
        original(self, batch)

    monkeypatch.setattr(SAC, "update", update)
    transfer = TransferConfig("policy", str(source), actor_anchor=1.0, anchor_steps=100, anchor_final=0.25,
                              anchor_fade_steps=80, anchor_holds_temperature=True, zero_shot_episodes=0)
    train(tiny_config(task=tiny_task("goal"), transfer=transfer), tmp_path / "run")
    held = {alpha for anchored, alpha in alphas if anchored}
    free = [alpha for anchored, alpha in alphas if not anchored]
    assert len(held) == 1 and len(free) > 10  # anchored from step 50 to 230 of 300 (the test above)
    assert len(set(free[1:])) > 1 and free[0] == held.pop()  # the first free update starts where it was held


@pytest.mark.parametrize("preset, expected", [
    ("whole", dict(mode="whole", replay=True, critic_warmup=5000, critic_pretrain=0, actor_anchor=1.0,
                   anchor_steps=10000, anchor_final=0.1)),
    ("policy", dict(mode="policy", replay=True, temperature="source", critic_pretrain=20000, actor_anchor=1.0,
                    anchor_steps=10000, anchor_final=0.1, anchor_fade_steps=90000, anchor_holds_temperature=False,
                    fresh_critic_layer_norm=True)),
    ("whole_paper", dict(mode="whole", replay=False, critic_warmup=0, actor_anchor=0.0)),
    ("policy_paper", dict(mode="policy", replay=False, critic_pretrain=0, actor_anchor=0.0, temperature=None)),
])
def test_the_transfer_presets_are_the_measured_settings(preset, expected):
    # docs/transfer.md: bench finetune's replay_warmup_anchor and policy_layer_norm_fade, and the paper's pipeline.
    transfer = composed([f"transfer={preset}", "transfer.source=somewhere"]).transfer
    assert {k: getattr(transfer, k) for k in expected} == expected


def test_a_layer_normalised_fresh_critic_is_the_run_agents_and_only_for_policy_only_transfer(source, tmp_path):
    from trifinger_mj.config import config_from_dict, config_to_dict
    transfer = TransferConfig("policy", str(source), fresh_critic_layer_norm=True, zero_shot_episodes=0)
    config = tiny_config(task=tiny_task("goal"), transfer=transfer)
    assert config.agent.critic_layer_norm  # what the run builds, saves and is resumed or evaluated with
    assert config_from_dict(config_to_dict(config)) == config
    train(config, tmp_path / "run")
    parts = torch.load(tmp_path / "run" / "checkpoints" / "final.pt", weights_only=False)["parts"]
    assert any(k.startswith("norm_weights") for k in parts["critic"])
    source_parts = torch.load(source / "checkpoints" / "final.pt", weights_only=False)["parts"]
    assert not any(k.startswith("norm_weights") for k in source_parts["critic"])
    with pytest.raises(ValueError, match="fresh_critic_layer_norm=true .* 'whole', whose critic is the source's"):
        TransferConfig("whole", "s", fresh_critic_layer_norm=True)
    with pytest.raises(ValueError, match="transfer.fresh_critic_layer_norm"):
        TransferConfig("policy", "s", fresh_critic_layer_norm=1)
    with pytest.raises(ValueError, match="agent.crossq=true"):
        tiny_config(transfer=transfer, agent=dataclasses.replace(config.agent, critic_layer_norm=False, crossq=True, tau=1.0))


def test_the_policy_preset_records_the_layer_normalised_critic_it_builds(tmp_path):
    config = composed(["transfer=policy", "transfer.source=somewhere"])
    assert config.transfer.fresh_critic_layer_norm and config.agent.critic_layer_norm
