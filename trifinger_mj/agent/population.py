"""A population: K independent SAC agents whose updates run as one batched computation.

Each member is an agent of its own (initialisation, temperature, optimizer state, update count, learning
rate); its replay buffer, env and exploration stay its own outside this class. The members' weights are
stacked on a leading member axis, so each layer of all K actors, or of all 2K Q networks, is one batched
matrix product, and one population update costs less than K single ones (docs/benchmarks.md).

The one-agent `SAC` is the reference and the interface to everything else: `Population(agents)` stacks K
of them, and `copy_member_to(k, agent)` writes member k back into one, so checkpoints, evaluation and
transfer use the one-agent code unchanged. The losses are sac.py's, one per member, summed so that each
member's gradient is what it would be alone. Each member keeps its own Adam step count and learning rate:
StackedAdam runs torch's fused Adam kernel once per member, over its slices of the stacked tensors.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import numpy as np
import torch
from torch import nn

from trifinger_mj.agent.networks import LOG_STD_MAX, LOG_STD_MIN, Actor, SquashedGaussian, TwinQ
from trifinger_mj.agent.replay import Batch
from trifinger_mj.agent.sac import (
    METRIC_NAMES,
    SAC,
    GraphedUpdates,
    actor_loss,
    anchor_kl,
    anchored_actor_loss,
    cloned_actor_loss,
    clear_grads,
    critic_loss,
    polyak_update,
    td_target,
    temperature_loss,
)

# Settings members may differ in: the train loop sets each member's learning rate.
PER_MEMBER_SETTINGS = ("lr", "lr_final")
# SACConfig options a population refuses, with the value it needs: CrossQ's batch statistics and a delayed
# actor step are not batched here (train such runs one per process).
UNBATCHED_OPTIONS = {"crossq": False, "policy_delay": 1}

# Where member k lives in a stacked tensor, as a view shaped like that member's own tensor.
MemberView = Callable[[torch.Tensor, int], torch.Tensor]


def _row(stacked: torch.Tensor, k: int) -> torch.Tensor:
    return stacked[k]


def _pair(stacked: torch.Tensor, k: int) -> torch.Tensor:  # a twin critic: rows 2k and 2k + 1
    return stacked[2 * k : 2 * k + 2]


def _linear_weight(stacked: torch.Tensor, k: int) -> torch.Tensor:  # nn.Linear keeps [out, in]
    return stacked[k].T


def _linear_bias(stacked: torch.Tensor, k: int) -> torch.Tensor:
    return stacked[k, 0]


class StackedActor(SquashedGaussian):
    """K actors' MLPs with their weights stacked: each layer one ``baddbmm`` over [K, B, in] inputs."""

    def __init__(self, actors: Sequence[Actor], action_low: torch.Tensor, action_high: torch.Tensor) -> None:
        linears = [[m for m in actor.net if isinstance(m, nn.Linear)] for actor in actors]
        super().__init__(linears[0][-1].out_features // 2, action_low, action_high)
        members = len(actors)
        self.weights = nn.ParameterList(
            [nn.Parameter(torch.empty(members, layer.in_features, layer.out_features)) for layer in linears[0]])
        self.biases = nn.ParameterList([nn.Parameter(torch.empty(members, 1, layer.out_features)) for layer in linears[0]])

    def params_and_views(self) -> list[tuple[nn.Parameter, MemberView]]:
        """The stacked parameters in the order of one Actor's ``parameters()``, with their member views."""
        return [pair for w, b in zip(self.weights, self.biases) for pair in ((w, _linear_weight), (b, _linear_bias))]

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log-std for observations [K, B, obs_dim]."""
        x = obs
        for i, (weight, bias) in enumerate(zip(self.weights, self.biases)):
            x = torch.baddbmm(bias, x, weight)
            if i < len(self.weights) - 1:
                x = x.relu_()
        mean, log_std = x.chunk(2, dim=-1)
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)


class StackedAdam:
    """Adam (torch's fused kernel, the one the one-agent SAC steps with; no weight decay) on tensors stacked on
    a member axis, with one step count and one learning rate per member. A tensor may hold several rows per
    member (a twin critic holds two). One kernel call per member, over that member's slices of every tensor:
    a single pass over the weights, where the same formula written with foreach ops takes nine."""

    def __init__(self, params: Sequence[torch.Tensor], members: int, betas: tuple[float, float] = (0.9, 0.999),
                 eps: float = 1e-8) -> None:
        self.params = list(params)
        self.members = members
        self.betas, self.eps = betas, eps
        device = self.params[0].device
        self.exp_avgs = [torch.zeros_like(p) for p in self.params]
        self.exp_avg_sqs = [torch.zeros_like(p) for p in self.params]
        self.steps = torch.zeros(members, device=device)
        self.lr = torch.zeros(members, device=device)
        self._rows = [p.shape[0] // members for p in self.params]
        # Member k's slices, fixed views of the stacked tensors (its step count and rate too, which the kernel
        # reads on the device: a captured CUDA graph replays them as they are then).
        self._member_params = [self._slices(self.params, k) for k in range(members)]
        self._member_avgs = [self._slices(self.exp_avgs, k) for k in range(members)]
        self._member_avg_sqs = [self._slices(self.exp_avg_sqs, k) for k in range(members)]
        self._member_steps = [[self.steps[k]] * len(self.params) for k in range(members)]

    def _slices(self, tensors: Sequence[torch.Tensor], k: int) -> list[torch.Tensor]:
        return [t[k * rows:(k + 1) * rows] for t, rows in zip(tensors, self._rows)]

    @torch.no_grad()
    def step(self) -> None:
        beta1, beta2 = self.betas
        grads = [p.grad for p in self.params]
        self.steps += 1
        for k in range(self.members):
            torch._fused_adam_(self._member_params[k], self._slices(grads, k), self._member_avgs[k],
                               self._member_avg_sqs[k], [], self._member_steps[k], lr=self.lr[k], beta1=beta1,
                               beta2=beta2, weight_decay=0.0, eps=self.eps, amsgrad=False, maximize=False)

    @torch.no_grad()
    def load_member(self, k: int, optimizer: torch.optim.Adam, member_params: Sequence[torch.Tensor],
                    views: Sequence[MemberView]) -> None:
        """Member k's moments, step count and learning rate from a one-agent Adam (zeros if it never stepped)."""
        states = [optimizer.state.get(p) for p in member_params]
        for exp_avg, exp_avg_sq, state, view in zip(self.exp_avgs, self.exp_avg_sqs, states, views):
            view(exp_avg, k).copy_(state["exp_avg"] if state else 0.0)
            view(exp_avg_sq, k).copy_(state["exp_avg_sq"] if state else 0.0)
        self.steps[k] = float(states[0]["step"]) if states[0] else 0.0
        self.lr[k] = optimizer.param_groups[0]["lr"]

    @torch.no_grad()
    def store_member(self, k: int, optimizer: torch.optim.Adam, member_params: Sequence[torch.Tensor],
                     views: Sequence[MemberView]) -> None:
        """Write member k into a one-agent Adam, as torch's fused Adam keeps its state."""
        steps = float(self.steps[k])
        optimizer.param_groups[0]["lr"] = float(self.lr[k])
        if steps == 0:  # never stepped: a fresh optimizer has no state either
            optimizer.state.clear()
            return
        for p, exp_avg, exp_avg_sq, view in zip(member_params, self.exp_avgs, self.exp_avg_sqs, views):
            # Contiguous, as the parameter is: torch's fused Adam pairs moments and weights by memory order.
            optimizer.state[p] = {"step": torch.tensor(steps, dtype=torch.float32, device=p.device),
                                  "exp_avg": view(exp_avg, k).contiguous().clone(),
                                  "exp_avg_sq": view(exp_avg_sq, k).contiguous().clone()}


class Population(GraphedUpdates):
    """K SAC agents with the same networks, trained in one batched update.

    Members may differ in their weights, temperatures, optimizer states, update counts and learning rates;
    the rest of their SACConfig must be the same (PER_MEMBER_SETTINGS lists what may differ).
    """

    def __init__(self, agents: Sequence[SAC]) -> None:
        if not agents:
            raise ValueError("a Population needs at least one agent")
        first = agents[0]

        def shared_settings(agent: SAC) -> dict:
            return {k: v for k, v in dataclasses.asdict(agent.config).items() if k not in PER_MEMBER_SETTINGS}

        for k, agent in enumerate(agents):
            if shared_settings(agent) != shared_settings(first) or (agent.obs_dim, agent.act_dim) != (first.obs_dim, first.act_dim):
                raise ValueError(f"population member {k} has other networks or settings than member 0 "
                                 f"(members may differ only in {list(PER_MEMBER_SETTINGS)})")
            if not (torch.equal(agent.action_low, first.action_low) and torch.equal(agent.action_high, first.action_high)):
                raise ValueError(f"population member {k} has other action bounds than member 0")
        for name, needed in UNBATCHED_OPTIONS.items():
            if getattr(first.config, name) != needed:
                raise ValueError(f"a Population does not batch SACConfig.{name}={getattr(first.config, name)!r} "
                                 f"(it needs {name}={needed!r}); train these runs one per process (population=1)")
        self.size = members = len(agents)
        self.config = first.config
        self.device = first.device
        self.obs_dim, self.act_dim = first.obs_dim, first.act_dim
        self.target_entropy = first.target_entropy
        hidden = first.config.hidden_sizes

        self.actor = StackedActor([a.actor for a in agents], first.action_low, first.action_high).to(self.device)
        layer_norm = first.config.critic_layer_norm
        self.critic = TwinQ(self.obs_dim, self.act_dim, hidden, 2 * members, layer_norm).to(self.device)
        self.critic_target = TwinQ(self.obs_dim, self.act_dim, hidden, 2 * members, layer_norm).to(self.device)
        self.critic_target.requires_grad_(False)
        self.log_alpha = nn.Parameter(torch.zeros(members, device=self.device))
        actor_views = self.actor.params_and_views()
        self._actor_params = [p for p, _ in actor_views]
        self._critic_params = list(self.critic.parameters())
        self._target_params = list(self.critic_target.parameters())
        # (stacked tensors, the member's tensors, views) per part; the Adam of each trainable part.
        self._parts: list[tuple[list[torch.Tensor], Callable[[SAC], list[torch.Tensor]], list[MemberView]]] = [
            (self._actor_params, lambda a: a._actor_params, [v for _, v in actor_views]),
            (self._critic_params, lambda a: a._critic_params, [_pair] * len(self._critic_params)),
            (self._target_params, lambda a: a._target_params, [_pair] * len(self._target_params)),
            ([self.log_alpha], lambda a: [a.log_alpha], [_row]),
        ]
        betas = (first.config.adam_beta1, 0.999)
        self.actor_optimizer = StackedAdam(self._actor_params, members, betas)
        self.critic_optimizer = StackedAdam(self._critic_params, members, betas)
        self.alpha_optimizer = StackedAdam([self.log_alpha], members, betas)
        self._optimizers = [  # (stacked Adam, the member's Adam, part index in _parts)
            (self.actor_optimizer, lambda a: a.actor_optimizer, 0),
            (self.critic_optimizer, lambda a: a.critic_optimizer, 1),
            (self.alpha_optimizer, lambda a: a.alpha_optimizer, 3),
        ]
        self.num_updates = [0] * members
        self.actor_frozen = False  # critic-only updates for every member (SAC.set_actor_frozen)
        self.anchor: StackedActor | None = None
        self.anchor_holds_temperature = False
        self.anchor_weight = torch.zeros(members, device=self.device)
        if any(a.anchor is not None for a in agents):
            holds = {a.anchor_holds_temperature for a in agents if a.anchor is not None}
            if len(holds) > 1:
                raise ValueError("a Population's members hold their temperature while anchored all or none "
                                 "(transfer.anchor_holds_temperature must be shared)")
            self.set_anchors([a.anchor for a in agents], holds_temperature=holds.pop())
        self.clone_rows = 0
        self.clone_weight = torch.zeros(members, device=self.device)
        self.set_cloning([a.clone_rows for a in agents], [float(a.clone_weight) for a in agents])
        self._metric_sums = torch.zeros(members, len(METRIC_NAMES), device=self.device)
        self._metric_count = 0
        for k, agent in enumerate(agents):
            self.copy_member_from(k, agent)
        self.discard_graph()

    @torch.no_grad()
    def copy_member_from(self, k: int, agent: SAC) -> None:
        """Member k becomes `agent`: weights, temperature, optimizer states, update count, learning rate."""
        for stacked, member_params, views in self._parts:
            for s, m, view in zip(stacked, member_params(agent), views):
                view(s, k).copy_(m)
        for stacked_adam, member_adam, part in self._optimizers:
            stacked_adam.load_member(k, member_adam(agent), self._parts[part][1](agent), self._parts[part][2])
        self.num_updates[k] = agent.num_updates

    @torch.no_grad()
    def copy_member_to(self, k: int, agent: SAC) -> None:
        """Write member k into a one-agent SAC (to checkpoint, evaluate or hand it on)."""
        for stacked, member_params, views in self._parts:
            for s, m, view in zip(stacked, member_params(agent), views):
                m.copy_(view(s, k))
        for stacked_adam, member_adam, part in self._optimizers:
            stacked_adam.store_member(k, member_adam(agent), self._parts[part][1](agent), self._parts[part][2])
        agent.num_updates = self.num_updates[k]
        agent.discard_graph()  # its optimizer states were replaced

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """One action per member for observations [K, obs_dim], as float32 numpy [K, act_dim]."""
        with torch.inference_mode():
            obs_t = torch.as_tensor(obs, dtype=torch.float32, device=self.device).unsqueeze(1)
            action = self.actor.deterministic(obs_t) if deterministic else self.actor.explore(obs_t)
            return action.squeeze(1).cpu().numpy()

    def set_learning_rates(self, lrs: Sequence[float]) -> None:
        """One learning rate per member, for its actor, critic and temperature alike. The rates live in a
        device tensor that a captured CUDA graph reads, so a new rate needs no new capture."""
        rates = torch.as_tensor(list(lrs), dtype=torch.float32, device=self.device)
        for optimizer in (self.actor_optimizer, self.critic_optimizer, self.alpha_optimizer):
            optimizer.lr.copy_(rates)

    def _q(self, critic: TwinQ, obs: torch.Tensor, action: torch.Tensor, detach_params: bool = False) -> torch.Tensor:
        """Each member's two Q values, [K, 2, B], for inputs [K, B, dim]: member k's pair sees member k's batch."""
        q = critic(obs.repeat_interleave(2, dim=0), action.repeat_interleave(2, dim=0), detach_params)
        return q.view(self.size, 2, -1)

    def set_actor_frozen(self, frozen: bool) -> None:
        """SAC.set_actor_frozen for all members at once (they step in lockstep)."""
        if frozen != self.actor_frozen:
            self.discard_graph()
        self.actor_frozen = frozen

    @torch.no_grad()
    def set_anchors(self, actors: Sequence[Actor | None], holds_temperature: bool = False) -> None:
        """SAC.set_anchor for every member at once: all anchored (one actor each) or none (all None)."""
        self.discard_graph()
        self.anchor_holds_temperature = holds_temperature
        if all(a is None for a in actors):
            self.anchor = None
            return
        if any(a is None for a in actors):
            raise ValueError("a Population anchors all its members or none (transfer.actor_anchor must be shared)")
        low, high = self.actor.action_bias - self.actor.action_scale, self.actor.action_bias + self.actor.action_scale
        anchor = StackedActor(actors, low.cpu(), high.cpu())
        for (stacked, view), k_params in zip(anchor.params_and_views(), zip(*(a.parameters() for a in actors))):
            for k, m in enumerate(k_params):
                view(stacked, k).copy_(m)
        self.anchor = anchor.to(self.device).requires_grad_(False)

    def set_anchor_weights(self, weights: Sequence[float]) -> None:
        """Each member's anchor weight (SAC.set_anchor_weight), in a device tensor a captured graph reads."""
        self.anchor_weight.copy_(torch.as_tensor(list(weights), dtype=torch.float32, device=self.device))

    def set_cloning(self, rows: Sequence[int], weights: Sequence[float]) -> None:
        """SAC.set_cloning for every member at once; the members that clone share one number of rows."""
        cloning = {r for r, w in zip(rows, weights) if r and w}
        if len(cloning) > 1:
            raise ValueError(f"a Population's members clone demonstrations from one number of batch rows, got "
                             f"{sorted(cloning)} (demos.fraction must be shared)")
        self.discard_graph()
        self.clone_rows = cloning.pop() if cloning else 0
        self.clone_weight.copy_(torch.as_tensor([w if r else 0.0 for r, w in zip(rows, weights)],
                                                dtype=torch.float32, device=self.device))

    def update(self, batch: Batch) -> None:
        """One gradient step for every member; ``batch`` has a leading member axis ([K, B, ...])."""
        if self.config.cuda_graph:
            self._update_graphed(batch)
        else:
            self._update(batch)
        self.num_updates = [n + 1 for n in self.num_updates]
        self._metric_count += 1

    def _update(self, batch: Batch) -> None:
        cfg = self.config
        alpha = self.log_alpha.detach().exp().unsqueeze(-1)  # [K, 1]

        # The same steps as SAC._update, with one loss per member, summed: no member's gradient sees another's.
        with torch.no_grad():
            next_action, next_log_prob = self.actor.sample(batch.next_obs)
            next_q = self._q(self.critic_target, batch.next_obs, next_action)
            target = td_target(batch.rewards, batch.dones, next_q, next_log_prob, alpha, cfg.gamma)
        q = self._q(self.critic, batch.obs, batch.actions)
        loss_q = critic_loss(q, target)
        clear_grads(self._critic_params)
        loss_q.sum().backward()
        self.critic_optimizer.step()

        with torch.set_grad_enabled(not self.actor_frozen):
            mean, log_std = self.actor(batch.obs)
            action, log_prob = self.actor.sample_from(mean, log_std)
            q_pi = self._q(self.critic, batch.obs, action, detach_params=True)
            loss_pi = actor_loss(log_prob, q_pi, alpha)
            if self.anchor is not None:
                with torch.no_grad():
                    anchor_mean, anchor_log_std = self.anchor(batch.obs)
                kl = anchor_kl(mean, log_std, anchor_mean, anchor_log_std)
                loss_pi = anchored_actor_loss(loss_pi, q_pi, kl, self.anchor_weight)
            if self.clone_rows:
                loss_pi = cloned_actor_loss(loss_pi, q_pi, self.actor, mean, batch.actions[:, :self.clone_rows],
                                            self.clone_weight)
            loss_alpha = temperature_loss(self.log_alpha, log_prob, self.target_entropy)
        if not self.actor_frozen:
            learn_alpha = cfg.learn_alpha and not (self.anchor is not None and self.anchor_holds_temperature)
            clear_grads(self._actor_params + [self.log_alpha])
            (loss_pi + loss_alpha if learn_alpha else loss_pi).sum().backward()
            self.actor_optimizer.step()
            if learn_alpha:
                self.alpha_optimizer.step()

        polyak_update(self._target_params, self._critic_params, cfg.tau)

        with torch.no_grad():
            self._metric_sums += torch.stack(
                [loss_q, loss_pi, loss_alpha, alpha.squeeze(-1), q.mean((-2, -1)), -log_prob.mean(-1)], dim=1)

    def metrics(self) -> list[dict[str, float]]:
        """Per member, SAC.metrics(): means over the updates since the last call, update count, learning rate."""
        lrs = self.critic_optimizer.lr.tolist()
        counters = [{"updates": float(n), "lr": lr} for n, lr in zip(self.num_updates, lrs)]
        if self._metric_count == 0:
            return counters
        means = (self._metric_sums / self._metric_count).tolist()
        self._metric_sums.zero_()
        self._metric_count = 0
        return [{**dict(zip(METRIC_NAMES, row)), **c} for row, c in zip(means, counters)]
