"""The SAC's options for more learning per second (n-step returns, layer-normalised critics, CrossQ, a delayed
actor step, Adam's beta1): each against a reference computation, their checkpoint parts, the n-step replay
buffer against a hand computation, populations, and the presets they leave unchanged."""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from trifinger_mj.agent import PRESETS, SAC, ReplayBuffer, SACConfig, TwinQ, load, save
from trifinger_mj.agent.networks import RENORM_EPS, RENORM_WARMUP, BatchRenorm
from trifinger_mj.agent.population import Population
from trifinger_mj.agent.replay import Batch
from trifinger_mj.agent.sac import td_target

from helpers import TINY_AGENT, assert_members_update_as_alone, tiny_config

pytestmark = pytest.mark.integration


CPU = SACConfig(device="cpu", hidden_sizes=(16, 16), batch_size=8, buffer_size=1000, lr=1e-2)
CROSSQ = dict(crossq=True, tau=1.0, policy_delay=3, adam_beta1=0.5)  # CrossQ's recipe
VARIANTS = {  # name: SACConfig overrides
    "plain": {},
    "n_step": dict(n_step=3),
    "layer_norm": dict(critic_layer_norm=True),
    "crossq": CROSSQ,
    "policy_delay": dict(policy_delay=2),
    "adam_beta1": dict(adam_beta1=0.5),
}


def config(**overrides) -> SACConfig:
    return dataclasses.replace(CPU, **overrides)


def random_batch(seed: int, size: int = 8, obs_dim: int = 5, act_dim: int = 2) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(torch.randn(size, obs_dim, generator=g), torch.rand(size, act_dim, generator=g) * 2 - 1,
                 torch.randn(size, generator=g), torch.randn(size, obs_dim, generator=g),
                 (torch.rand(size, generator=g) > 0.7).float())


@pytest.fixture
def no_policy_noise(monkeypatch):
    """The policy's noise set to zero, so that an agent and its reference draw the same actions."""
    monkeypatch.setattr(torch, "randn_like", lambda t, **kw: torch.zeros_like(t))


# --- config --------------------------------------------------------------------------------------


def test_the_causalworld_preset_is_unchanged_and_every_option_is_off():
    assert PRESETS["causalworld"].to_dict() == {
        "gamma": 0.95, "tau": 0.001, "lr": 1e-4, "lr_final": None, "batch_size": 256, "buffer_size": 1_000_000,
        "hidden_sizes": [256, 256], "learning_starts": 1000, "updates_per_step": 1.0, "alpha": 0.001,
        "learn_alpha": False, "target_entropy": None, "timeout_as_terminal": True, "device": "auto",
        "cuda_graph": False, "n_step": 1, "critic_layer_norm": False, "crossq": False, "policy_delay": 1,
        "adam_beta1": 0.9}
    cpu_fast = PRESETS["cpu_fast"]  # the options it has adopted: 3-step returns, layer-normalised critics
    assert (cpu_fast.lr, cpu_fast.lr_final, cpu_fast.batch_size, cpu_fast.hidden_sizes, cpu_fast.updates_per_step,
            cpu_fast.n_step, cpu_fast.critic_layer_norm) == (1e-3, 1e-4, 128, (128, 128), 0.5, 3, True)
    assert not PRESETS["causalworld"].critic_layer_norm  # the paper's SAC as it was
    for preset in PRESETS.values():
        assert (preset.crossq, preset.policy_delay, preset.adam_beta1) == (False, 1, 0.9)


@pytest.mark.parametrize("overrides, message", [
    (dict(n_step=0), r"SACConfig\.n_step=0 is invalid: it must be a positive integer"),
    (dict(n_step=2.0), r"SACConfig\.n_step=2\.0"),
    (dict(critic_layer_norm="yes"), r"SACConfig\.critic_layer_norm='yes'.*True or False"),
    (dict(crossq=1), r"SACConfig\.crossq=1.*True or False"),
    (dict(policy_delay=0), r"SACConfig\.policy_delay=0.*positive integer"),
    (dict(adam_beta1=1.0), r"SACConfig\.adam_beta1=1\.0.*0 <= adam_beta1 < 1"),
    (dict(crossq=True), r"SACConfig\.tau=0\.005 is invalid: it must be 1\.0 when crossq=True"),
    (dict(crossq=True, tau=1.0, critic_layer_norm=True), r"SACConfig\.critic_layer_norm=True.*when crossq=True"),
    (dict(policy_delay=3, cuda_graph=True), r"SACConfig\.policy_delay=3 is invalid: it must be 1 when cuda_graph"),
])
def test_bad_option_values_fail_naming_the_field(overrides, message):
    with pytest.raises(ValueError, match=message):
        SACConfig(**overrides)


# --- the critics' forward passes ---------------------------------------------------------------------


def test_layer_norm_critic_normalises_each_hidden_layer_before_its_relu():
    torch.manual_seed(0)
    critic = TwinQ(5, 2, (8, 8), layer_norm=True)
    with torch.no_grad():  # scales and shifts away from the identity they start at
        for p in [*critic.norm_weights, *critic.norm_biases]:
            p.normal_()
    obs, action = torch.randn(10, 5), torch.randn(10, 2)
    q = critic(obs, action)

    def layer_norm(x, i, net):
        normed = (x - x.mean(-1, keepdim=True)) / torch.sqrt(x.var(-1, keepdim=True, correction=0) + 1e-6)
        return normed * critic.norm_weights[i][net, 0] + critic.norm_biases[i][net, 0]

    for net in range(2):
        x = obs @ critic.obs_weight[net] + action @ critic.act_weight[net] + critic.in_bias[net]
        x = torch.relu(layer_norm(x, 0, net))
        x = torch.relu(layer_norm(x @ critic.hidden_weights[0][net] + critic.hidden_biases[0][net], 1, net))
        torch.testing.assert_close(q[net], x @ critic.out_weight[net, 0] + critic.out_bias[net])


def renorm_reference(x, weight, bias, running_mean, running_var, warm: bool):
    """Ioffe (2017), Algorithm 1, over the batch axis 1: r and d are constants of the backward pass."""
    mean, var = x.mean(1, keepdim=True), x.var(1, keepdim=True, correction=0)
    std = torch.sqrt(var + RENORM_EPS)
    running_std = torch.sqrt(running_var + RENORM_EPS)
    r = (std / running_std).clamp(1 / 3, 3).detach() if warm else torch.ones(())
    d = ((mean - running_mean) / running_std).clamp(-5, 5).detach() if warm else torch.zeros(())
    return ((x - mean) / std * r + d) * weight + bias, mean.detach(), var.detach()


@pytest.mark.parametrize("warm", [False, True])
def test_batch_renorm_against_the_algorithm_in_training_mode(warm):
    """Plain batch normalisation during the warm-up, then renormalised towards running statistics chosen
    so that r and d clip for some features and not for others; outputs, gradients and the running update."""
    torch.manual_seed(0)
    norm = BatchRenorm(2, 4)
    with torch.no_grad():
        norm.weight.normal_()
        norm.bias.normal_()
        norm.running_mean.copy_(torch.tensor([0.0, 0.5, 8.0, -9.0]).expand(2, 1, 4))
        norm.running_var.copy_(torch.tensor([1.0, 0.01, 0.5, 30.0]).expand(2, 1, 4))
        norm.steps.fill_(RENORM_WARMUP if warm else 0)
    running_mean, running_var = norm.running_mean.clone(), norm.running_var.clone()
    x = (torch.randn(2, 16, 4) * 2 + 1).requires_grad_()
    ref_x = x.detach().clone().requires_grad_()
    ref_w, ref_b = norm.weight.detach().clone().requires_grad_(), norm.bias.detach().clone().requires_grad_()

    out = norm(x, train=True)
    expected, mean, var = renorm_reference(ref_x, ref_w, ref_b, running_mean, running_var, warm)
    torch.testing.assert_close(out, expected)
    upstream = torch.randn_like(out)
    (out * upstream).sum().backward()
    (expected * upstream).sum().backward()
    for ours, theirs in ((x.grad, ref_x.grad), (norm.weight.grad, ref_w.grad), (norm.bias.grad, ref_b.grad)):
        torch.testing.assert_close(ours, theirs)
    torch.testing.assert_close(norm.running_mean, 0.99 * running_mean + 0.01 * mean)
    torch.testing.assert_close(norm.running_var, 0.99 * running_var + 0.01 * var)  # the biased batch variance
    assert norm.steps.item() == (RENORM_WARMUP if warm else 0) + 1


def test_batch_renorm_in_evaluation_mode_uses_the_running_statistics_and_changes_nothing():
    norm = BatchRenorm(2, 3)
    with torch.no_grad():
        norm.running_mean.fill_(2.0)
        norm.running_var.fill_(4.0)
        norm.weight.fill_(3.0)
    x = torch.randn(2, 5, 3)
    torch.testing.assert_close(norm(x, train=False), (x - 2.0) / np.sqrt(4.0 + RENORM_EPS) * 3.0)
    assert norm.steps.item() == 0 and torch.all(norm.running_mean == 2.0)


# --- one update against a reference ------------------------------------------------------------------


def reference_update(agent: SAC, optimizers: dict, batch: Batch, actor_steps: bool) -> None:
    """One SAC update written out with plain torch and torch.optim.Adam (nothing from sac.py's update)."""
    cfg = agent.config
    alpha = agent.log_alpha.detach().exp()
    with torch.no_grad():
        next_action, next_log_prob = agent.actor.sample(batch.next_obs)
    if cfg.crossq:  # one forward pass in training mode over both halves; the live critic gives the target
        q_all = agent.critic(torch.cat([batch.obs, batch.next_obs]), torch.cat([batch.actions, next_action]), train=True)
        q, next_q = q_all[:, : len(batch.obs)], q_all[:, len(batch.obs):].detach()
    else:
        with torch.no_grad():
            next_q = agent.critic_target(batch.next_obs, next_action)
        q = agent.critic(batch.obs, batch.actions)
    y = batch.rewards + cfg.gamma * (1 - batch.dones) * (torch.minimum(next_q[0], next_q[1]) - alpha * next_log_prob)
    loss = 0.5 * (((q[0] - y.detach()) ** 2).mean() + ((q[1] - y.detach()) ** 2).mean())
    optimizers["critic"].zero_grad()
    loss.backward()
    optimizers["critic"].step()
    if actor_steps:
        action, log_prob = agent.actor.sample(batch.obs)
        q_pi = agent.critic(batch.obs, action)  # the running statistics of a batch-renormalised critic
        actor_loss = (alpha * log_prob - torch.minimum(q_pi[0], q_pi[1])).mean()
        alpha_loss = -agent.log_alpha * (log_prob.detach().mean() + agent.target_entropy)
        optimizers["actor"].zero_grad()
        optimizers["alpha"].zero_grad()
        (actor_loss + alpha_loss).backward()
        optimizers["actor"].step()
        optimizers["alpha"].step()
    with torch.no_grad():
        online = [*agent.critic.parameters(), *agent.critic.buffers()]
        for target, value in zip([*agent.critic_target.parameters(), *agent.critic_target.buffers()], online):
            target.copy_((1 - cfg.tau) * target + cfg.tau * value)


@pytest.mark.parametrize("variant", ["plain", "layer_norm", "crossq", "policy_delay", "adam_beta1"])
def test_updates_match_the_reference(variant, no_policy_noise):
    cfg = config(**VARIANTS[variant])
    torch.manual_seed(0)
    agent = SAC(5, 2, cfg)
    ref = copy.deepcopy(agent)
    betas = (cfg.adam_beta1, 0.999)
    optimizers = {name: torch.optim.Adam(params, lr=cfg.lr, betas=betas) for name, params in
                  (("actor", ref.actor.parameters()), ("critic", ref.critic.parameters()), ("alpha", [ref.log_alpha]))}
    actor_before = [p.detach().clone() for p in agent.actor.parameters()]
    for n in range(3):
        batch = random_batch(n)
        agent.update(batch)
        reference_update(ref, optimizers, batch, actor_steps=(n + 1) % cfg.policy_delay == 0)
        for part in ("actor", "critic", "critic_target"):
            for (name, ours), theirs in zip(getattr(agent, part).state_dict().items(),
                                            getattr(ref, part).state_dict().values()):
                torch.testing.assert_close(ours, theirs, rtol=1e-4, atol=1e-5, msg=f"update {n + 1}: {part}.{name}")
        torch.testing.assert_close(agent.log_alpha, ref.log_alpha, rtol=1e-4, atol=1e-6)
        if n + 1 < cfg.policy_delay:  # no actor step yet
            assert all(torch.equal(a, b) for a, b in zip(actor_before, agent.actor.parameters()))
    assert agent.num_updates == 3


def test_crossq_has_no_target_network_and_normalises_by_both_halves_of_the_batch(no_policy_noise):
    torch.manual_seed(0)
    agent = SAC(5, 2, config(**CROSSQ))
    batch = random_batch(0)
    next_action = agent.actor.deterministic(batch.next_obs).detach()
    agent.update(batch)
    critic = agent.critic
    # The input statistics moved towards the joint batch of (s, a) and (s', a'), once: the actor loss used the
    # running statistics without changing them.
    torch.testing.assert_close(critic.obs_norm.running_mean[0, 0], 0.01 * torch.cat([batch.obs, batch.next_obs]).mean(0))
    torch.testing.assert_close(critic.act_norm.running_mean[1, 0],
                               0.01 * torch.cat([batch.actions, next_action]).mean(0))
    assert [m.steps.item() for m in (critic.obs_norm, *critic.hidden_norms)] == [1.0, 1.0, 1.0]
    # The target critic is the critic itself (tau = 1 copies weights and statistics), as in CrossQ's code.
    for ours, target in zip(critic.state_dict().values(), agent.critic_target.state_dict().values()):
        assert torch.equal(ours, target)
    assert all(g["betas"] == (0.5, 0.999) for o in (agent.actor_optimizer, agent.critic_optimizer)
               for g in o.param_groups)


def test_the_delayed_actor_reports_its_metrics_over_its_own_steps():
    torch.manual_seed(0)
    agent = SAC(5, 2, config(policy_delay=3))
    for n in range(2):
        agent.update(random_batch(n))
    assert set(agent.metrics()) == {"critic_loss", "alpha", "q_mean", "updates", "lr"}  # no actor step yet
    for n in range(4):  # updates 3 to 6: actor steps at the 3rd and the 6th
        agent.update(random_batch(n))
    metrics = agent.metrics()
    assert {"actor_loss", "alpha_loss", "entropy"} <= set(metrics) and metrics["updates"] == 6.0
    assert all(np.isfinite(v) for v in metrics.values())


def test_an_n_step_batch_gives_the_n_step_td_target():
    """The buffer's rows put gamma^k (k the steps summed) into the agent's unchanged TD target."""
    gamma = 0.9
    buffer = ReplayBuffer(10, 1, 1, n_step=3, gamma=gamma)
    rewards = [1.0, 2.0, 3.0, 4.0]
    for t, r in enumerate(rewards):  # one episode of 4 steps, cut by its time limit
        buffer.add(np.array([t]), np.zeros(1), r, np.array([t + 1]), False, t == 3)
    next_v = torch.arange(len(buffer), dtype=torch.float32) + 10.0  # a soft value per row
    target = td_target(buffer.rewards[:4], buffer.dones[:4], torch.stack([next_v, next_v + 1]),
                       torch.zeros(4), torch.tensor(0.0), gamma)
    expected = [1 + 0.9 * 2 + 0.81 * 3 + 0.729 * 10, 2 + 0.9 * 3 + 0.81 * 4 + 0.729 * 11,
                3 + 0.9 * 4 + 0.81 * 12, 4 + 0.9 * 13]  # the last two returns end at the time limit
    torch.testing.assert_close(target, torch.tensor(expected))
    assert buffer.next_obs[:4, 0].tolist() == [3.0, 4.0, 4.0, 4.0]


# --- checkpoint parts ----------------------------------------------------------------------------------


def trained(cfg: SACConfig, seed: int) -> SAC:
    torch.manual_seed(seed)
    agent = SAC(5, 2, cfg)
    for n in range(3):
        agent.update(random_batch(n + 10 * seed))
    return agent


def state(agent: SAC, part: str) -> dict[str, torch.Tensor]:
    if part == "log_alpha":
        return {"log_alpha": agent.log_alpha.detach().clone()}
    return {k: v.clone() for k, v in getattr(agent, part).state_dict().items()}


def same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("part", ["actor", "critic", "critic_target", "log_alpha"])
def test_each_part_saves_and_loads_on_its_own(variant, part, tmp_path):
    cfg = config(**VARIANTS[variant])
    source, fresh = trained(cfg, seed=0), trained(cfg, seed=1)
    save(tmp_path / "agent.pt", source)
    before = {p: state(fresh, p) for p in ("actor", "critic", "critic_target", "log_alpha")}
    load(tmp_path / "agent.pt", fresh, (part,))
    assert same(state(fresh, part), state(source, part))  # batch-renormalisation statistics included
    for other, values in before.items():
        if other == part or (part == "critic" and other == "critic_target"):
            continue
        assert same(state(fresh, other), values), other
    if part == "critic":  # the target starts again from the loaded critic, as at construction
        assert same(state(fresh, "critic_target"), state(source, "critic"))


def test_actors_load_across_variants_but_critics_of_another_kind_do_not(tmp_path):
    crossq, plain = trained(config(**CROSSQ), seed=0), SAC(5, 2, CPU)
    save(tmp_path / "crossq.pt", crossq)
    load(tmp_path / "crossq.pt", plain, ("actor",))  # a policy-only transfer from CrossQ into a plain SAC
    assert same(state(plain, "actor"), state(crossq, "actor"))
    with pytest.raises(ValueError, match=r"part 'critic' does not fit: entries \['act_norm\.bias'.*only in the file"):
        load(tmp_path / "crossq.pt", plain, ("critic",))
    save(tmp_path / "plain.pt", plain)
    with pytest.raises(ValueError, match=r"part 'critic' does not fit: .*\['norm_biases\.0'.*only in the agent"):
        load(tmp_path / "plain.pt", SAC(5, 2, config(critic_layer_norm=True)), ("critic",))


# --- n-step returns in the replay buffer -------------------------------------------------------------------


def add_episode(buffer: ReplayBuffer, start: int, rewards: list[float], end: str) -> None:
    """An episode whose observations count env steps from `start`; it ends 'terminated' or 'truncated'."""
    for i, r in enumerate(rewards):
        last = i == len(rewards) - 1
        buffer.add(np.full(3, start + i), np.full(2, -(start + i)), r, np.full(3, start + i + 1),
                   last and end == "terminated", last and end == "truncated")


@pytest.mark.parametrize("timeout_as_terminal", [False, True])
def test_n_step_rows_against_a_hand_computation(timeout_as_terminal):
    g = 0.5
    buffer = ReplayBuffer(20, 3, 2, timeout_as_terminal=timeout_as_terminal, n_step=3, gamma=g)
    add_episode(buffer, 0, [1.0, 2.0], end="none")  # still running: nothing known yet
    assert len(buffer) == 0
    add_episode(buffer, 2, [3.0, 4.0, 5.0], end="truncated")  # steps 0-4, cut by the time limit
    add_episode(buffer, 10, [6.0, 7.0], end="terminated")  # steps 10-11, a terminal state
    add_episode(buffer, 20, [8.0], end="terminated")
    timeout = 1.0 if timeout_as_terminal else None
    rows = [  # (obs, reward, next_obs, done): a return over k steps bootstraps with done = 1 - g^(k-1)
        (0, 1 + g * 2 + g * g * 3, 3, 1 - g * g),
        (1, 2 + g * 3 + g * g * 4, 4, 1 - g * g),
        (2, 3 + g * 4 + g * g * 5, 5, timeout or 1 - g * g),  # the time limit cuts it after three steps ...
        (3, 4 + g * 5, 5, timeout or 1 - g),  # ... and these two after two and one
        (4, 5.0, 5, timeout or 0.0),
        (10, 6 + g * 7, 12, 1.0),  # terminal: no bootstrap, whatever k
        (11, 7.0, 12, 1.0),
        (20, 8.0, 21, 1.0),
    ]
    assert len(buffer) == len(rows)
    obs, reward, next_obs, done = (list(c) for c in zip(*rows))
    assert buffer.obs[: len(rows), 0].tolist() == obs and buffer.actions[: len(rows), 0].tolist() == [-o for o in obs]
    np.testing.assert_allclose(buffer.rewards[: len(rows)].numpy(), reward, rtol=1e-6)
    assert buffer.next_obs[: len(rows), 0].tolist() == next_obs
    np.testing.assert_allclose(buffer.dones[: len(rows)].numpy(), done, rtol=1e-6)


def test_n_step_rows_are_written_as_their_returns_become_known():
    buffer = ReplayBuffer(4, 3, 2, n_step=3, gamma=0.9)  # capacity 4: the ring wraps
    sizes = []
    for t in range(7):
        buffer.add(np.full(3, t), np.zeros(2), 1.0, np.full(3, t + 1), False, False)
        sizes.append(len(buffer))
    assert sizes == [0, 0, 1, 2, 3, 4, 4]
    assert buffer.obs[:, 0].tolist() == [4.0, 1.0, 2.0, 3.0] and buffer.pos == 1  # steps 0-4; 0 overwritten


def test_n_step_buffer_takes_one_transition_at_a_time_and_needs_gamma():
    with pytest.raises(ValueError, match=r"gamma=None is invalid: n_step=3 needs the discount"):
        ReplayBuffer(10, 3, 2, n_step=3)
    with pytest.raises(ValueError, match=r"n_step=0 is invalid"):
        ReplayBuffer(10, 3, 2, n_step=0, gamma=0.9)
    buffer = ReplayBuffer(10, 3, 2, n_step=3, gamma=0.9)
    with pytest.raises(ValueError, match=r"obs has shape \[4, 3\]; with n_step=3 it takes one transition at a time"):
        buffer.add(np.zeros((4, 3)), np.zeros((4, 2)), np.zeros(4), np.zeros((4, 3)), np.zeros(4, bool), np.zeros(4, bool))


def test_n_step_state_keeps_the_waiting_transitions(tmp_path):
    """Stopped mid-episode and restored, a buffer writes the same rows as one that went on."""
    straight = ReplayBuffer(20, 3, 2, n_step=3, gamma=0.9, seed=1)
    add_episode(straight, 0, [1.0, 2.0], end="none")
    torch.save(straight.state_dict(), tmp_path / "replay.pt")
    saved = torch.load(tmp_path / "replay.pt", weights_only=True)  # plain data, as a run's replay.pt
    assert len(straight) == 0 and saved["window"]["obs"].shape == (2, 3)
    restored = ReplayBuffer(20, 3, 2, n_step=3, gamma=0.9)
    restored.load_state_dict(saved)
    for buffer in (straight, restored):
        add_episode(buffer, 2, [3.0, 4.0], end="truncated")
    assert len(restored) == len(straight) == 4
    for name in Batch._fields:
        assert torch.equal(getattr(restored, name), getattr(straight, name)), name

    one_step = ReplayBuffer(20, 3, 2, gamma=0.9)  # e.g. a transfer source's buffer: rows kept, window dropped
    one_step.load_state_dict(straight.state_dict() | {"window": saved["window"]})
    assert len(one_step) == 4 and len(one_step._window) == 0
    assert torch.equal(one_step.dones[:4], straight.dones[:4])
    with pytest.raises(ValueError, match=r"3-step returns discounted with gamma=0.9; this buffer's gamma is 0.99"):
        ReplayBuffer(20, 3, 2, n_step=3, gamma=0.99).load_state_dict(saved)


def test_a_state_saved_before_n_step_existed_loads():
    buffer = ReplayBuffer(10, 3, 2)
    add_episode(buffer, 0, [1.0, 2.0], end="terminated")
    old = {k: v for k, v in buffer.state_dict().items() if k not in ("n_step", "gamma", "window")}
    other = ReplayBuffer(10, 3, 2, n_step=3, gamma=0.9)
    other.load_state_dict(old)
    assert len(other) == 2 and other.dones[:2].tolist() == [0.0, 1.0]


# --- populations -------------------------------------------------------------------------------------


def test_a_population_with_layer_norm_critics_and_beta1_updates_as_its_members_alone(no_policy_noise):
    cfg = config(critic_layer_norm=True, adam_beta1=0.5, n_step=3)
    torch.manual_seed(0)
    assert_members_update_as_alone([SAC(5, 2, cfg) for _ in range(2)], lambda n, k: random_batch(10 * n + k), 3)


@pytest.mark.parametrize("overrides, name", [(CROSSQ, "crossq"), (dict(policy_delay=2), "policy_delay")])
def test_a_population_refuses_what_it_does_not_batch_naming_the_setting(overrides, name):
    with pytest.raises(ValueError, match=rf"does not batch SACConfig\.{name}=.*population=1"):
        Population([SAC(5, 2, config(**overrides)) for _ in range(2)])


# --- in the training loop ------------------------------------------------------------------------------


@pytest.mark.parametrize("variant", ["layer_norm", "crossq"])
def test_the_options_train_with_another_update_rate_and_batch_size(variant, tmp_path):
    """updates_per_step and batch_size, the loop's trade-off, with each option: 2 updates of batch 16 per step."""

    from trifinger_mj.training import train

    agent = dataclasses.replace(TINY_AGENT, updates_per_step=2.0, batch_size=16, **VARIANTS[variant])
    summary = train(tiny_config(agent=agent, total_steps=150), tmp_path)
    assert summary["env_steps"] == 150 and summary["updates"] == 2 * (150 - 50 + 1)
    assert np.isfinite(summary["final_eval"]["fractional_success_mean"])


def test_the_loop_trains_and_resumes_with_an_n_step_buffer(tmp_path, monkeypatch):
    """As it will once trifinger_mj/training.py builds its buffer with n_step and gamma (docs/agent.md): here
    that one change is patched in. A run stopped and resumed keeps its n-step rows and waiting transitions."""
    import functools

    from trifinger_mj import training

    agent = dataclasses.replace(TINY_AGENT, n_step=3)
    monkeypatch.setattr(training, "ReplayBuffer", functools.partial(ReplayBuffer, n_step=3, gamma=agent.gamma))
    training.train(tiny_config(agent=agent, total_steps=100, save_replay=True), tmp_path)
    summary = training.train(tiny_config(agent=agent, total_steps=150, save_replay=True), tmp_path)  # extended
    assert summary["env_steps"] == 150 and summary["updates"] == 150 - 50 + 1
    replay = torch.load(tmp_path / "checkpoints" / "replay.pt", weights_only=True)
    assert replay["n_step"] == 3 and replay["size"] == 150  # 25-step episodes: every row written at its end
    assert sorted(set(np.round(replay["dones"].tolist(), 6))) == [0.0, round(1 - agent.gamma, 6),
                                                                   round(1 - agent.gamma**2, 6)]


# --- the learning bench -----------------------------------------------------------------------------------


def fake_run(folder, episodes, evaluations, n_step=1, learning_starts=100, final=None):
    """A finished run's files as train and evaluate write them: episodes [(env_step, wall_time)], evaluations
    [(env_step, fractional success)], its replay buffer's n_step, the final held-out evaluation."""
    import json

    import yaml

    from trifinger_mj.bench import learning

    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(yaml.safe_dump({"agent": {"n_step": 3, "learning_starts": learning_starts}}))
    (folder / "episodes.csv").write_text("env_step,wall_time\n" + "".join(f"{s},{w}\n" for s, w in episodes))
    (folder / "evaluations.csv").write_text("env_step,fractional_success_mean\n"
                                            + "".join(f"{s},{v}\n" for s, v in evaluations))
    (folder / "summary.json").write_text(json.dumps({"env_steps": episodes[-1][0], "wall_time_s": episodes[-1][1]}))
    (folder / "checkpoints").mkdir()
    torch.save({"n_step": n_step}, folder / "checkpoints" / "replay.pt")
    if final is not None:
        (folder / "eval").mkdir()
        (folder / "eval" / "results.json").write_text(json.dumps({
            "meta": {"episodes": 100, "seed": learning.HELD_OUT_SEED},
            "splits": {"in": {"fractional_success_mean": final, "success_mean": 0.5}}}))


def test_the_bench_measures_time_to_each_threshold_and_the_final_evaluation(tmp_path):
    from trifinger_mj.bench import learning

    episodes = [(125 * k, 0.5 * k) for k in range(1, 81)]  # 250 env steps/s
    fake_run(tmp_path / "a", episodes, [(5000, 0.3), (7500, 0.85), (10000, 0.7)], final=0.8)
    run = learning.measure_run(tmp_path / "a", (0.5, 0.8, 0.9), episodes=100)
    assert run["reached"] == {0.5: (7500, 0.5), 0.8: (7500, 0.5), 0.9: (None, None)}  # 30 s = 0.5 min
    assert run["final"] == 0.8 and run["steps_per_s"] == pytest.approx(250.0)
    assert learning.learning_rate_of(tmp_path / "a") == pytest.approx(250.0)
    slow = {**run, "reached": {0.5: (10000, 0.7), 0.8: (None, None), 0.9: (None, None)}}
    assert learning.median_time([run, slow, run], 0.5) == (0.5, 7500.0, 3)
    assert learning.median_time([run, slow, slow], 0.8) == (np.inf, np.inf, 1)  # the median seed never got there


def test_the_bench_stops_where_the_n_step_returns_did_not_reach_the_run(tmp_path):
    from trifinger_mj.bench import learning

    episodes = [(125, 1.0), (250, 2.0)]
    fake_run(tmp_path / "one_step", episodes, [(250, 0.0)], n_step=1)
    fake_run(tmp_path / "three_step", episodes, [(250, 0.0)], n_step=3)
    assert "must build its ReplayBuffer with n_step=cfg.n_step" in learning.check_options(tmp_path / "one_step")
    assert learning.check_options(tmp_path / "three_step") is None


def test_the_bench_exports_each_finished_run_and_a_fresh_clone_trains_only_the_rest(tmp_path):
    import json
    import shutil

    from trifinger_mj.bench import learning

    out, results = tmp_path / "runs", tmp_path / "results"
    episodes = [(125 * k, 0.5 * k) for k in range(1, 81)]  # 10,000 env steps
    fake_run(out / "goal" / "crossq" / "name" / "seed=0", episodes, [(5000, 0.35), (10000, 0.55)], final=0.6)
    fake_run(out / "goal" / "crossq" / "name" / "seed=1", episodes, [(5000, 0.2), (10000, 0.4)])  # not evaluated
    budget = {"crossq": {"rate": 250.0, "minutes": 1.0, "total_steps": 10000}}
    (results).mkdir()
    (results / "budgets.json").write_text(json.dumps(budget))

    def commands(seed):
        return list(learning.run_commands(out, results, "goal", "crossq", seed, 10000, 100))

    assert commands(0) == []  # trained and evaluated: exported, nothing to run
    assert [c[2] for c in commands(1)] == ["trifinger_mj.evaluate"]  # trained, not evaluated: not exported
    record = learning.read_record(results / "runs" / "goal" / "crossq" / "seed=0")
    assert record["reached"] == {0.3: (5000, 1 / 3), 0.5: (10000, 2 / 3)}  # at 250 env steps/s
    assert record["final"] == 0.6 and record["final_episodes"] == 100

    shutil.rmtree(out)  # a fresh clone: only the results folder
    assert commands(0) == []
    assert [c[2] for c in commands(1)] == ["trifinger_mj.train"]
    assert learning.exported_record(results, "goal", "crossq", 0, 20000, 100) is None  # a longer budget: train again
    assert learning.main(["--report-only", "--variants", "n_step3", "--tasks", "fixed", "--seeds", "2",
                          "--out", str(out), "--results", str(results)]) == 0
    table = (results / "table.md").read_text()
    assert "**goal**" in table and "| crossq | 1 |" in table and "0.600 +- 0.000 (1 seeds)" in table
    assert "**fixed**" not in table  # nothing of it was run


def test_variants_added_later_are_budgeted_beside_a_reference_measured_again(tmp_path, monkeypatch):
    import json

    from trifinger_mj.bench import learning

    def fake_rate_runs(jobs, parallel, logs):  # each rate run at 400 env steps/s, CrossQ's at 200
        for _, commands in jobs:
            command = next(commands)
            out_dir = Path(next(c for c in command if c.startswith("out_dir="))[len("out_dir="):])
            step_s = 1 / 200 if "agent.crossq=true" in command else 1 / 400
            fake_run(out_dir / "name" / "seed=0", [(125 * k, 125 * k * step_s) for k in range(1, 9)], [(1000, 0.0)],
                     n_step=3)

    monkeypatch.setattr(learning, "run_all", fake_rate_runs)
    out, results = tmp_path / "runs", tmp_path / "results"
    results.mkdir()
    (results / "budgets.json").write_text(json.dumps({"n_step3": {"rate": 500.0, "minutes": 1.0, "total_steps": 30000}}))
    plan = learning.budgets(out, results, ["n_step3", "crossq"], 1.0, 1000, 2)
    # n_step3 ran at 500/s then and 400/s beside CrossQ now: CrossQ's 200/s is 250/s on that day's machine.
    assert plan["crossq"]["rate"] == pytest.approx(250.0) and plan["crossq"]["total_steps"] == 15000
    assert plan["crossq"]["reference"] == "n_step3" and plan["crossq"]["measured_rate"] == pytest.approx(200.0)
    assert plan["n_step3"] == {"rate": 500.0, "minutes": 1.0, "total_steps": 30000}  # kept as measured then
    assert json.loads((results / "budgets.json").read_text())["crossq"]["total_steps"] == 15000
    assert (out / "rates" / "n_step3-beside-crossq").is_dir()
    with pytest.raises(ValueError, match="for 1.0 minutes, not 2.0"):
        learning.budgets(out, results, ["crossq"], 2.0, 1000, 2)
