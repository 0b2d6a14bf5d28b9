"""The SAC agent: config, networks, losses, one update, devices, and a learning run on Pendulum."""

from __future__ import annotations

import copy
import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
import torch

from trifinger_mj.agent import PRESETS, SAC, Actor, ReplayBuffer, SACConfig, TwinQ, from_preset, resolve_device
from trifinger_mj.agent.sac import actor_loss, adam_step, critic_loss, polyak_update, td_target, temperature_loss

from helpers import evaluate_return

pytestmark = pytest.mark.unit

CPU = SACConfig(device="cpu", hidden_sizes=(32, 32), batch_size=16, buffer_size=1000)


def filled_buffer(obs_dim: int = 5, act_dim: int = 2, n: int = 200, seed: int = 0) -> ReplayBuffer:
    rng = np.random.default_rng(seed)
    buffer = ReplayBuffer(n, obs_dim, act_dim, seed=seed)
    terminated = rng.random(n) < 0.1
    buffer.add(
        rng.standard_normal((n, obs_dim)),
        rng.uniform(-1, 1, (n, act_dim)),
        rng.standard_normal(n),
        rng.standard_normal((n, obs_dim)),
        terminated,
        np.zeros(n, dtype=bool),
    )
    return buffer


# --- config --------------------------------------------------------------------------------------


def test_causalworld_preset_is_the_papers_baseline():
    cfg = PRESETS["causalworld"]
    assert (cfg.gamma, cfg.tau, cfg.lr, cfg.batch_size, cfg.buffer_size) == (0.95, 0.001, 1e-4, 256, 1_000_000)
    assert (cfg.alpha, cfg.learn_alpha, cfg.hidden_sizes) == (0.001, False, (256, 256))
    assert (cfg.learning_starts, cfg.updates_per_step, cfg.timeout_as_terminal) == (1000, 1.0, True)


def test_from_preset_overrides_and_rejects_unknown_names():
    cfg = from_preset("cpu_fast", device="cpu", hidden_sizes=[64, 64])
    assert cfg.device == "cpu" and cfg.hidden_sizes == (64, 64)
    with pytest.raises(ValueError, match=r"'nope'.*\['causalworld', 'cpu_fast'\]"):
        from_preset("nope")
    with pytest.raises(ValueError, match=r"\['learning_rate'\].*'lr'"):
        from_preset("causalworld", learning_rate=1e-3)


@pytest.mark.parametrize(
    "field, value",
    [("lr", 0.0), ("lr", -1e-4), ("tau", 0.0), ("tau", 1.5), ("gamma", 1.0), ("batch_size", 0),
     ("hidden_sizes", ()), ("hidden_sizes", (64, 0)), ("alpha", 0.0), ("device", "tpu"), ("updates_per_step", 0)],
)
def test_config_rejects_bad_values_naming_the_field(field, value):
    with pytest.raises(ValueError, match=rf"SACConfig\.{field}="):
        SACConfig(**{field: value})


# --- networks ------------------------------------------------------------------------------------


def test_actor_log_prob_matches_torch_distributions():
    torch.manual_seed(0)
    low, high = torch.tensor([-2.0, 0.0, -1.0]), torch.tensor([2.0, 1.0, 3.0])
    actor = Actor(4, 3, (16,), low, high)
    obs = torch.randn(64, 4)
    torch.manual_seed(1)
    action, log_prob = actor.sample(obs)
    torch.manual_seed(1)
    mean, log_std = actor(obs)
    scale, bias = (high - low) / 2, (high + low) / 2
    dist = torch.distributions.TransformedDistribution(
        torch.distributions.Normal(mean, log_std.exp()),
        [torch.distributions.TanhTransform(), torch.distributions.AffineTransform(bias, scale)],
    )
    expected = dist.log_prob(action.clamp(low + 1e-6, high - 1e-6)).sum(-1)
    assert ((action >= low) & (action <= high)).all()
    torch.testing.assert_close(log_prob, expected, atol=2e-3, rtol=1e-4)
    torch.testing.assert_close(actor.deterministic(obs), torch.tanh(mean) * scale + bias)


def test_twin_q_is_two_independent_mlps():
    torch.manual_seed(0)
    critic = TwinQ(5, 2, (8, 8))
    obs, action = torch.randn(10, 5), torch.randn(10, 2)
    q = critic(obs, action)
    assert q.shape == (2, 10)
    for i in range(2):
        x = torch.relu(obs @ critic.obs_weight[i] + action @ critic.act_weight[i] + critic.in_bias[i])
        x = torch.relu(x @ critic.hidden_weights[0][i] + critic.hidden_biases[0][i])
        expected = x @ critic.out_weight[i, 0] + critic.out_bias[i]
        torch.testing.assert_close(q[i], expected)
    assert not torch.equal(q[0], q[1])


def test_detached_critic_gives_action_gradients_but_no_weight_gradients():
    torch.manual_seed(0)
    critic = TwinQ(5, 2, (8,))
    obs, action = torch.randn(10, 5), torch.randn(10, 2, requires_grad=True)
    critic(obs, action, detach_params=True).sum().backward()
    assert all(p.grad is None for p in critic.parameters())
    detached_grad = action.grad.clone()
    action.grad = None
    critic(obs, action).sum().backward()
    torch.testing.assert_close(action.grad, detached_grad)


# --- losses --------------------------------------------------------------------------------------


def test_td_target_takes_the_smaller_q_and_masks_done():
    rewards, dones = torch.tensor([1.0, 2.0]), torch.tensor([0.0, 1.0])
    next_q = torch.tensor([[5.0, 3.0], [4.0, 9.0]])  # min over networks: [4, 3]
    next_log_prob = torch.tensor([-1.0, -2.0])
    target = td_target(rewards, dones, next_q, next_log_prob, torch.tensor(0.5), gamma=0.9)
    # Bootstraps where not done: 1 + 0.9 * (4 + 0.5); the done transition keeps its reward only.
    torch.testing.assert_close(target, torch.tensor([1.0 + 0.9 * 4.5, 2.0]))


def test_critic_loss_is_half_the_sum_of_both_mses():
    q = torch.tensor([[1.0, 2.0], [0.0, 4.0]])
    target = torch.tensor([1.0, 1.0])
    mse = [torch.nn.functional.mse_loss(q[i], target) for i in range(2)]
    torch.testing.assert_close(critic_loss(q, target), 0.5 * (mse[0] + mse[1]))


def test_actor_loss_uses_the_smaller_q():
    log_prob, q_pi = torch.tensor([-1.0, 1.0]), torch.tensor([[3.0, 0.0], [2.0, 5.0]])
    expected = ((0.1 * -1.0 - 2.0) + (0.1 * 1.0 - 0.0)) / 2  # min over networks: [2, 0]
    torch.testing.assert_close(actor_loss(log_prob, q_pi, torch.tensor(0.1)), torch.tensor(expected))


def test_temperature_loss_raises_alpha_when_entropy_is_below_target():
    log_alpha = torch.tensor(0.5, requires_grad=True)
    log_prob = torch.tensor([1.0, 2.0], requires_grad=True)  # entropy -1.5, target entropy -1: too low
    loss = temperature_loss(log_alpha, log_prob, target_entropy=-1.0)
    loss.backward()
    torch.testing.assert_close(loss, torch.tensor(-0.5 * 0.5))  # -log(alpha) * mean(log pi + target)
    assert log_alpha.grad < 0  # gradient descent raises log alpha
    assert log_prob.grad is None  # the actor gets nothing from this loss


def test_polyak_update_moves_target_by_tau():
    target, online = [torch.zeros(3), torch.ones(2)], [torch.ones(3), torch.full((2,), 3.0)]
    polyak_update(target, online, tau=0.25)
    torch.testing.assert_close(target[0], torch.full((3,), 0.25))
    torch.testing.assert_close(target[1], torch.full((2,), 1.5))


@pytest.mark.parametrize("options", [{}, {"amsgrad": True}, {"weight_decay": 0.1}])
def test_adam_step_is_torchs_fused_adam_step_bit_for_bit(options):
    """Through the first step, a learning-rate change and a state reload, with torch's fallbacks."""
    torch.manual_seed(0)
    ours = [torch.nn.Parameter(torch.randn(3, 4)), torch.nn.Parameter(torch.randn(4))]
    theirs = [torch.nn.Parameter(p.detach().clone()) for p in ours]
    opt_ours = torch.optim.Adam(ours, lr=1e-2, fused=True, **options)
    opt_theirs = torch.optim.Adam(theirs, lr=1e-2, fused=True, **options)
    for step in range(6):
        grads = [torch.randn_like(p) for p in ours]
        for params, grad in ((ours, grads), (theirs, grads)):
            for p, g in zip(params, grad):
                p.grad = g.clone()
        if step == 2:
            for opt in (opt_ours, opt_theirs):
                opt.param_groups[0]["lr"] = 3e-3
        if step == 4:
            opt_ours.load_state_dict(copy.deepcopy(opt_theirs.state_dict()))  # a load shares tensors
        adam_step(opt_ours)
        opt_theirs.step()
        for a, b in zip(ours, theirs):
            assert torch.equal(a, b), step
    assert torch.equal(opt_ours.state[ours[0]]["step"], opt_theirs.state[theirs[0]]["step"])


def test_adam_step_steps_through_torch_where_the_private_kernel_is_gone(monkeypatch):
    param = torch.nn.Parameter(torch.ones(3))
    optimizer = torch.optim.Adam([param], lr=0.1, fused=True)
    param.grad = torch.ones(3)
    optimizer.step()  # the state exists: adam_step would take its direct path
    monkeypatch.delattr(torch, "_fused_adam_")
    calls = []
    monkeypatch.setattr(optimizer, "step", lambda: calls.append(1))
    adam_step(optimizer)
    assert calls == [1]


# --- the agent -----------------------------------------------------------------------------------


def test_update_steps_every_network_and_the_target_by_tau():
    torch.manual_seed(0)
    agent = SAC(5, 2, CPU)
    before = {name: [p.detach().clone() for p in module.parameters()]
              for name, module in (("actor", agent.actor), ("critic", agent.critic))}
    target_before = [p.clone() for p in agent.critic_target.parameters()]
    log_alpha_before = agent.log_alpha.item()
    agent.update(filled_buffer().sample(16))
    for name, module in (("actor", agent.actor), ("critic", agent.critic)):
        assert all(not torch.equal(a, b) for a, b in zip(before[name], module.parameters())), name
    assert agent.log_alpha.item() != log_alpha_before
    for old, new, online in zip(target_before, agent.critic_target.parameters(), agent.critic.parameters()):
        torch.testing.assert_close(new, old + CPU.tau * (online - old))
    assert agent.num_updates == 1


def test_fixed_temperature_stays_fixed():
    agent = SAC(5, 2, from_preset("causalworld", device="cpu", hidden_sizes=(16,), batch_size=16))
    buffer = filled_buffer()
    for _ in range(3):
        agent.update(buffer.sample(16))
    assert agent.alpha.item() == pytest.approx(0.001)


def test_update_never_syncs_with_the_host(monkeypatch):
    agent = SAC(5, 2, CPU)
    batch = filled_buffer().sample(16)
    agent.update(batch)  # the first update creates Adam's state through Optimizer.step; later ones skip it

    def forbidden(*args, **kwargs):
        raise AssertionError("host sync, or Optimizer.step, in the update")

    for name in ("item", "tolist", "numpy", "__bool__", "__float__", "__int__"):
        monkeypatch.setattr(torch.Tensor, name, forbidden)
    monkeypatch.setattr(torch.optim.Adam, "step", forbidden)  # so the direct fused-Adam path is the one checked
    agent.update(batch)
    monkeypatch.undo()
    assert agent.metrics()["updates"] == 2.0


def test_metrics_average_since_the_last_call_then_reset():
    torch.manual_seed(0)
    agent = SAC(5, 2, CPU)
    buffer = filled_buffer()
    for _ in range(4):
        agent.update(buffer.sample(16))
    metrics = agent.metrics()
    assert set(metrics) == {"critic_loss", "actor_loss", "alpha_loss", "alpha", "q_mean", "entropy", "updates", "lr"}
    assert metrics["updates"] == 4.0 and all(math.isfinite(v) for v in metrics.values())
    assert agent.metrics() == {"updates": 4.0, "lr": CPU.lr}


def test_learning_rate_schedule_is_constant_or_linear():
    assert SACConfig(lr=1e-3).learning_rate(0.7) == 1e-3
    linear = SACConfig(lr=1e-3, lr_final=1e-4)
    assert [linear.learning_rate(p) for p in (0.0, 1.0)] == [1e-3, 1e-4]
    assert linear.learning_rate(0.5) == pytest.approx(5.5e-4)
    assert linear.learning_rate(-1.0) == 1e-3 and linear.learning_rate(2.0) == 1e-4  # clamped to the run


def test_set_learning_rate_reaches_every_optimizer():
    agent = SAC(5, 2, CPU)
    agent.set_learning_rate(2e-5)
    groups = [g for o in (agent.actor_optimizer, agent.critic_optimizer, agent.alpha_optimizer) for g in o.param_groups]
    assert [g["lr"] for g in groups] == [2e-5] * 3 and agent.metrics()["lr"] == 2e-5


def test_lr_final_is_validated():
    with pytest.raises(ValueError, match=r"SACConfig\.lr_final=0\.0.*positive"):
        SACConfig(lr_final=0.0)
    with pytest.raises(ValueError, match=r"SACConfig\.lr_final=0\.0001.*cuda_graph"):
        SACConfig(lr_final=1e-4, cuda_graph=True)


def test_act_returns_numpy_actions_in_the_box():
    env_action = gym.spaces.Box(np.array([-2.0, 0.0], np.float32), np.array([2.0, 1.0], np.float32))
    agent = SAC.for_spaces(gym.spaces.Box(-np.inf, np.inf, (5,)), env_action, CPU)
    single = agent.act(np.zeros(5))
    batch = agent.act(np.zeros((7, 5)), deterministic=True)
    assert single.shape == (2,) and batch.shape == (7, 2) and batch.dtype == np.float32
    assert all(env_action.contains(a) for a in agent.act(np.random.default_rng(0).normal(size=(50, 5)) * 10))
    np.testing.assert_array_equal(batch, agent.act(np.zeros((7, 5)), deterministic=True))


def test_for_spaces_rejects_unbounded_or_discrete_actions():
    obs = gym.spaces.Box(-np.inf, np.inf, (5,))
    with pytest.raises(ValueError, match="bounded action space"):
        SAC.for_spaces(obs, gym.spaces.Box(-np.inf, np.inf, (2,)), CPU)
    with pytest.raises(ValueError, match="1-D Box action space"):
        SAC.for_spaces(obs, gym.spaces.Discrete(3), CPU)


def test_benchmark_flop_count_agrees_with_torchs_counter():
    from torch.utils.flop_counter import FlopCounterMode

    from trifinger_mj.bench.sac import update_flop

    agent = SAC(56, 9, SACConfig(device="cpu", hidden_sizes=(64, 64), batch_size=32))
    batch = filled_buffer(56, 9).sample(32)
    with FlopCounterMode(display=False) as counter:
        agent.update(batch)
    # The counter skips the in-place matmul of the critic's first-layer action rows (3 forward passes,
    # 2 networks) and the output layer's multiply-and-sum (6 forward, 4 weight- and 2 input-gradient uses).
    analytic, uncounted = update_flop(56, 9, (64, 64), 32), 2 * 32 * (3 * 2 * 9 * 64 + 12 * 64)
    assert analytic - uncounted <= counter.get_total_flops() <= analytic


def test_benchmark_without_sb3_says_how_to_install_it(monkeypatch, capsys):
    import importlib.util

    from trifinger_mj.bench import sac as bench

    find_spec = importlib.util.find_spec

    def without_sb3(name: str):
        return None if name == "stable_baselines3" else find_spec(name)

    monkeypatch.setattr(importlib.util, "find_spec", without_sb3)
    assert bench.main(["--threads", "1", "--seconds", "0.2", "--rounds", "1", "--hidden", "8", "--batch", "8"]) == 0
    out = capsys.readouterr().out
    assert "pip install -e .[bench]" in out
    assert "| 1 | " in out and "| - | - |" in out


def test_benchmark_profile_splits_an_update_into_parts_and_restores_them(capsys):
    import re

    from trifinger_mj.bench import sac as bench

    originals = [getattr(owner, name) for owner, name, _ in bench.UPDATE_PARTS]
    assert bench.main(["--profile", "--threads", "1", "--hidden", "8", "--batch", "8", "--updates", "10"]) == 0
    out = capsys.readouterr().out
    rows = dict(re.findall(r"^\| ([^|*]+?) \| ([\d.]+) \| \d+ % \|$", out, re.MULTILINE))
    assert set(rows) == {part for _, _, part in bench.UPDATE_PARTS} | {bench.OTHER_PART}
    # Every part ran inside the update, and none was counted twice: the remainder is not negative.
    assert all(float(ms) > 0 for ms in rows.values())
    assert re.search(r"matrix products take [\d.]+ ms per update, at [\d.]+ GFLOP/s \(\d+ % of the [\d.]+ GFLOP/s", out)
    assert [getattr(owner, name) for owner, name, _ in bench.UPDATE_PARTS] == originals


# --- devices -------------------------------------------------------------------------------------


def test_auto_device_is_cpu_without_cuda(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == torch.device("cpu")
    assert resolve_device("cpu") == torch.device("cpu")
    with pytest.raises(ValueError, match=r"device='cuda'.*is_available\(\) is False"):
        resolve_device("cuda")


def test_cuda_graph_on_the_cpu_is_a_clear_error():
    with pytest.raises(ValueError, match="cuda_graph=True needs a CUDA device"):
        SAC(5, 2, SACConfig(device="cpu", cuda_graph=True))


class FakeGraph:
    """Stands in for torch.cuda.CUDAGraph on the CPU: capture runs the update eagerly, replays count."""

    def __init__(self) -> None:
        self.replays = 0

    def replay(self) -> None:
        self.replays += 1


class FakeStream:
    def __init__(self, device=None) -> None:
        pass

    def wait_stream(self, other) -> None:
        pass


def test_cuda_graph_control_flow_with_stand_ins_on_the_cpu(monkeypatch):
    """Warm-up, one capture on a copy of the batch, then copy-and-replay; shape and lr changes handled."""
    import contextlib

    captures = []

    @contextlib.contextmanager
    def capture(graph):
        captures.append(graph)
        yield

    monkeypatch.setattr(torch.cuda, "CUDAGraph", FakeGraph)
    monkeypatch.setattr(torch.cuda, "graph", capture)
    monkeypatch.setattr(torch.cuda, "Stream", FakeStream)
    monkeypatch.setattr(torch.cuda, "stream", lambda stream: contextlib.nullcontext())
    monkeypatch.setattr(torch.cuda, "current_stream", lambda device=None: FakeStream())
    agent = SAC(5, 2, CPU)
    agent.config = dataclasses.replace(CPU, cuda_graph=True)  # past the constructor's device check
    buffer = filled_buffer()
    batches = [buffer.sample(16) for _ in range(6)]
    eager_updates = []
    monkeypatch.setattr(agent, "_update", lambda batch, real=agent._update: (eager_updates.append(batch), real(batch)))

    for batch in batches[:3]:
        agent.update(batch)
    assert len(eager_updates) == 3 and agent._graph is None  # GRAPH_WARMUP_UPDATES eager updates
    agent.update(batches[3])  # captured, on a static copy of the batch, then replayed once
    assert len(captures) == 1 and agent._graph is captures[0] and captures[0].replays == 1
    assert eager_updates[3] is agent._graph_batch and eager_updates[3] is not batches[3]
    assert all(torch.equal(s, b) for s, b in zip(agent._graph_batch, batches[3]))
    agent.update(batches[4])  # replay only: the fresh batch is copied into the static one
    assert len(eager_updates) == 4 and captures[0].replays == 2
    assert all(torch.equal(s, b) for s, b in zip(agent._graph_batch, batches[4]))
    assert agent.num_updates == 5

    static_before = [t.clone() for t in agent._graph_batch]
    with pytest.raises(ValueError, match=r"obs is \[8, 5\], captured \[16, 5\]"):
        agent.update(buffer.sample(8))
    assert all(torch.equal(s, b) for s, b in zip(agent._graph_batch, static_before))  # nothing half-copied

    agent.set_learning_rate(agent.critic_optimizer.param_groups[0]["lr"])  # unchanged: the graph stays
    assert agent._graph is captures[0]
    agent.set_learning_rate(1e-5)  # the graph replays the old rate: discarded, warmed up and captured anew
    assert agent._graph is None
    for batch in batches[:4]:
        agent.update(batch)
    assert len(captures) == 2 and len(eager_updates) == 8


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_graph_update_matches_eager_updates():
    # A near-deterministic policy (log-std pinned at its floor) and a negligible temperature make the
    # comparison independent of how graph replays draw their noise.
    config = SACConfig(device="cuda", hidden_sizes=(32, 32), batch_size=16, alpha=1e-8, learn_alpha=False)
    torch.manual_seed(0)
    graphed = SAC(5, 2, dataclasses.replace(config, cuda_graph=True))
    eager = SAC(5, 2, config)
    with torch.no_grad():
        head = graphed.actor.net[-1]
        head.weight[2:] = 0.0
        head.bias[2:] = -30.0
    for name in ("actor", "critic", "critic_target"):
        getattr(eager, name).load_state_dict(getattr(graphed, name).state_dict())
    cpu = filled_buffer()
    buffer = ReplayBuffer(200, 5, 2, device="cuda", seed=0)
    buffer.add(cpu.obs, cpu.actions, cpu.rewards, cpu.next_obs, cpu.dones.bool(), cpu.dones.bool())
    batches = [buffer.sample(16) for _ in range(10)]
    for agent in (graphed, eager):
        for batch in batches:
            agent.update(batch)
    assert graphed._graph is not None
    for module in ("actor", "critic", "critic_target"):
        for a, b in zip(getattr(graphed, module).parameters(), getattr(eager, module).parameters()):
            torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)
    assert graphed.metrics()["critic_loss"] == pytest.approx(eager.metrics()["critic_loss"], rel=1e-4)


# --- learning ------------------------------------------------------------------------------------


@pytest.mark.integration  # a learning run, not a unit
def test_learns_pendulum():
    """5000 env steps, 4000 updates: about 20 s here. A random policy scores about -1200 to -1500;
    seeds 0-6 all reached about -140 with these settings, so -400 leaves a wide margin."""
    seed, steps = 0, 5000
    torch.manual_seed(seed)
    env = gym.make("Pendulum-v1")
    config = SACConfig(
        gamma=0.99, tau=0.01, lr=1e-3, batch_size=128, buffer_size=steps, hidden_sizes=(64, 64), device="cpu"
    )
    agent = SAC.for_spaces(env.observation_space, env.action_space, config)
    buffer = ReplayBuffer(steps, 3, 1, seed=seed)
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    for step in range(steps):
        action = env.action_space.sample() if step < config.learning_starts else agent.act(obs)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        buffer.add(obs, action, reward, next_obs, terminated, truncated)
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()
        if step >= config.learning_starts:
            agent.update(buffer.sample(config.batch_size))
    assert evaluate_return(agent, env) > -400.0
