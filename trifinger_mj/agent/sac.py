"""Soft Actor-Critic (Haarnoja et al. 2018, with the learned temperature of the 2019 version).

Read top to bottom: the losses are small functions, and ``SAC.update`` strings them together in the
order of one gradient step (critic, actor, temperature, target). Nothing in ``update`` copies a value
to the host: the losses are summed into a device tensor that ``metrics()`` reads once when asked.

Options (SACConfig, all off by default; docs/agent.md#options-for-more-learning-per-second):
- ``n_step``: the replay buffer stores n-step returns (replay.py); the update is unchanged;
- ``critic_layer_norm``: RLPD's layer-normalised critic (networks.TwinQ);
- ``crossq``: CrossQ (Bhatt et al. 2024): a batch-renormalised critic, (s, a) and (s', a') through it in one
  forward pass so that both share the batch's statistics, and no target network (tau = 1);
- ``policy_delay``: the actor and temperature step every n-th update only (CrossQ: 3);
- ``adam_beta1``: Adam's first-moment decay (CrossQ: 0.5).
"""

from __future__ import annotations

import copy
import math

import gymnasium as gym
import numpy as np
import torch
import torch.nn.functional as F

from trifinger_mj.agent.config import SACConfig
from trifinger_mj.agent.networks import Actor, SquashedGaussian, TwinQ
from trifinger_mj.agent.replay import Batch

METRIC_NAMES = ("critic_loss", "actor_loss", "alpha_loss", "alpha", "q_mean", "entropy")
CRITIC_METRICS = ("critic_loss", "alpha", "q_mean")  # every update has them; the others come with actor steps
# Eager updates before a CUDA graph is captured: Adam creates its state and cuBLAS its workspaces lazily.
GRAPH_WARMUP_UPDATES = 3


# --- the losses ------------------------------------------------------------------------------------


def td_target(
    rewards: torch.Tensor,
    dones: torch.Tensor,
    next_q: torch.Tensor,
    next_log_prob: torch.Tensor,
    alpha: torch.Tensor,
    gamma: float,
) -> torch.Tensor:
    """r + gamma (1 - done) (min_i Q'_i(s', a') - alpha log pi(a'|s')): the clipped double-Q soft target.

    ``next_q`` is [2, B] from the target critic; everything else is [B] (alpha a scalar). For a population
    every shape has a leading member axis K (``next_q`` [K, 2, B], alpha [K, 1]).
    """
    soft_value = next_q.amin(-2) - alpha * next_log_prob
    return rewards + gamma * (1.0 - dones) * soft_value


def critic_loss(q: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Half the sum over both Q networks of their mean squared TD error (SB3's scaling), which is the
    mean over both: one fused op, where the written-out form costs five and their backward passes.
    A population's ``q`` [K, 2, B] gives one loss per member, [K]."""
    if q.ndim == 2:
        return F.mse_loss(q, target.expand_as(q))
    return F.mse_loss(q, target.unsqueeze(-2).expand_as(q), reduction="none").mean((-2, -1))


def actor_loss(log_prob: torch.Tensor, q_pi: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """E[alpha log pi(a|s) - min_i Q_i(s, a)], a ~ pi(.|s) reparameterised; ``q_pi`` is [2, B]
    (a population's [K, 2, B] gives one loss per member)."""
    return (alpha * log_prob - q_pi.amin(-2)).mean(-1)


def anchor_kl(mean: torch.Tensor, log_std: torch.Tensor, anchor_mean: torch.Tensor,
              anchor_log_std: torch.Tensor) -> torch.Tensor:
    """KL(anchor || policy) per observation, averaged over the batch (the last axis but one): the Gaussians
    before the tanh, which equals the squashed policies' KL, the squashing being the same bijection for both.
    Inputs are [..., B, act_dim]; a population's [K, B, act_dim] gives one value per member."""
    var_ratio = torch.exp(2.0 * (anchor_log_std - log_std))
    shift = (anchor_mean - mean) * torch.exp(-log_std)
    return (log_std - anchor_log_std + 0.5 * (var_ratio + shift * shift - 1.0)).sum(-1).mean(-1)


def q_scale(q_pi: torch.Tensor) -> torch.Tensor:
    """The batch's mean |min Q| (TD3+BC's normalisation), held constant: a regulariser's weight times it
    means the same whatever the reward's scale."""
    return q_pi.amin(-2).abs().mean(-1).detach()


def anchored_actor_loss(loss_pi: torch.Tensor, q_pi: torch.Tensor, kl: torch.Tensor,
                        weight: torch.Tensor) -> torch.Tensor:
    """The actor loss plus ``weight`` x the KL to the anchor, scaled by the batch's mean |Q| (q_scale): at
    weight 1 a unit of KL costs as much as losing the whole mean Q value."""
    return loss_pi + weight * q_scale(q_pi) * kl


def cloned_actor_loss(loss_pi: torch.Tensor, q_pi: torch.Tensor, actor: SquashedGaussian, mean: torch.Tensor,
                      demo_actions: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """The actor loss plus ``weight`` x mean|Q| x the squared distance between the deterministic action and
    the demonstrated one, summed over the action's dimensions and averaged over the demonstration rows,
    which are the batch's first rows (MixedReplay puts its offline rows first): TD3+BC's behaviour cloning
    with its normalisation (q_scale). ``mean`` is the actor's pre-tanh mean for the whole batch, ``demo_actions``
    [..., n, act_dim] the demonstration rows' actions."""
    n = demo_actions.shape[-2]
    distance = (actor.squash(mean[..., :n, :]) - demo_actions).square().sum(-1).mean(-1)
    return loss_pi + weight * q_scale(q_pi) * distance


def temperature_loss(log_alpha: torch.Tensor, log_prob: torch.Tensor, target_entropy: float) -> torch.Tensor:
    """-log(alpha) (log pi + target entropy): alpha rises while the entropy is below target (one loss per
    member of a population, whose ``log_alpha`` is [K])."""
    return -log_alpha * (log_prob.detach().mean(-1) + target_entropy)


def polyak_update(target: list[torch.Tensor], online: list[torch.Tensor], tau: float) -> None:
    """target <- target + tau (online - target), all tensors in one fused call."""
    with torch.no_grad():
        torch._foreach_lerp_(target, online, tau)


def adam_step(optimizer: torch.optim.Adam) -> None:
    """``optimizer.step()`` for a fused Adam, minus its Python bookkeeping.

    Optimizer.step spends ~0.15 ms per call grouping tensors and running hooks around one fused kernel,
    2-3 % of an update on this CPU. This makes the same two calls torch does (step counts, then the
    kernel) on the optimizer's own state, so results are bit-identical and its state_dict, learning-rate
    changes and checkpoints stay torch's. The first step, which creates the state, and any Adam variant
    this agent does not build (amsgrad, weight decay, ...) go through torch.
    """
    group = optimizer.param_groups[0]
    params = [p for p in group["params"] if p.grad is not None]
    kernel = getattr(torch, "_fused_adam_", None)  # private: should a torch version drop it, step through torch
    plain_fused = group["fused"] and not (group["amsgrad"] or group["maximize"] or group["weight_decay"])
    states = [optimizer.state.get(p) for p in params]  # .get: the state is a defaultdict
    if kernel is None or len(optimizer.param_groups) != 1 or not plain_fused or not all(states):
        optimizer.step()
        return
    steps = [state["step"] for state in states]
    torch._foreach_add_(steps, 1)
    kernel(
        params,
        [p.grad for p in params],
        [state["exp_avg"] for state in states],
        [state["exp_avg_sq"] for state in states],
        [],
        steps,
        lr=group["lr"],
        beta1=group["betas"][0],
        beta2=group["betas"][1],
        weight_decay=0.0,
        eps=group["eps"],
        amsgrad=False,
        maximize=False,
    )


def clear_grads(params: list[torch.Tensor]) -> None:
    """Optimizer.zero_grad(set_to_none=True) without its profiler hooks, which cost ~1 % of an update."""
    for p in params:
        p.grad = None


# --- the agent -------------------------------------------------------------------------------------


def resolve_device(name: str) -> torch.device:
    """'auto' is CUDA when this torch build sees a GPU, else the CPU; asking for absent CUDA is an error."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ValueError(
            f"device={name!r} was requested but torch.cuda.is_available() is False "
            f"(torch {torch.__version__}); use device='cpu' or 'auto'"
        )
    return torch.device(name)


class GraphedUpdates:
    """CUDA-graph replay of an agent's ``_update(batch)``: eager warm-up updates on a side stream, then one
    capture on static batch tensors, then copy-and-replay. Shared by the one-agent SAC and the population."""

    device: torch.device

    def _update_graphed(self, batch: Batch) -> None:
        """Eager warm-up on a side stream, then capture one update on static tensors and replay it."""
        if self._graph is not None:
            for name, static, fresh in zip(Batch._fields, self._graph_batch, batch):
                if fresh.shape != static.shape:
                    raise ValueError(
                        f"the captured CUDA-graph update takes batches shaped as at capture: {name} is "
                        f"{list(fresh.shape)}, captured {list(static.shape)}; call discard_graph() to capture anew"
                    )
            for static, fresh in zip(self._graph_batch, batch):
                static.copy_(fresh)
            self._graph.replay()
            return
        if self._eager_updates_since_reset < GRAPH_WARMUP_UPDATES:
            if self._warmup_stream is None:
                self._warmup_stream = torch.cuda.Stream(self.device)
            self._warmup_stream.wait_stream(torch.cuda.current_stream(self.device))
            with torch.cuda.stream(self._warmup_stream):
                self._update(batch)
            torch.cuda.current_stream(self.device).wait_stream(self._warmup_stream)
            self._eager_updates_since_reset += 1
            return
        self._graph_batch = Batch(*(t.clone() for t in batch))
        graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(graph):
            self._update(self._graph_batch)
        self._graph = graph
        graph.replay()  # capturing records the kernels without running them

    def discard_graph(self) -> None:
        """Forget a captured update, e.g. after optimizer states were replaced by a checkpoint load."""
        self._graph: torch.cuda.CUDAGraph | None = None
        self._graph_batch: Batch | None = None
        self._warmup_stream: torch.cuda.Stream | None = None
        self._eager_updates_since_reset = 0


class SAC(GraphedUpdates):
    """Actor, twin critic, its Polyak target and the temperature, with one Adam optimizer each."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        config: SACConfig | None = None,
        action_low: np.ndarray | None = None,
        action_high: np.ndarray | None = None,
    ) -> None:
        """Actions live in the box [action_low, action_high], [-1, 1] when not given."""
        self.config = config = config if config is not None else SACConfig()
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.device = resolve_device(config.device)
        if config.cuda_graph and self.device.type != "cuda":
            raise ValueError(
                f"SACConfig.cuda_graph=True needs a CUDA device, but device={config.device!r} resolved to "
                f"{self.device}; set cuda_graph=False on this machine"
            )
        low = torch.as_tensor(-np.ones(act_dim) if action_low is None else action_low, dtype=torch.float32)
        high = torch.as_tensor(np.ones(act_dim) if action_high is None else action_high, dtype=torch.float32)
        if low.shape != (act_dim,) or high.shape != (act_dim,) or not bool((high > low).all()):
            raise ValueError(
                f"action bounds must be two [{act_dim}] arrays with high > low everywhere; "
                f"got low={low.tolist()}, high={high.tolist()}"
            )

        self.action_low, self.action_high = low, high
        self.actor = Actor(obs_dim, act_dim, config.hidden_sizes, low, high).to(self.device)
        self.critic = TwinQ(obs_dim, act_dim, config.hidden_sizes, layer_norm=config.critic_layer_norm,
                            batch_renorm=config.crossq).to(self.device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        # Loads copy into these tensors in place, so the lists stay valid for the agent's lifetime.
        self._actor_params = list(self.actor.parameters())
        self._critic_params = list(self.critic.parameters())
        self._target_params = list(self.critic_target.parameters())
        # The Polyak step moves the batch-renormalisation statistics too (CrossQ's soft_update does).
        self._polyak_online = self._critic_params + list(self.critic.buffers())
        self._polyak_target = self._target_params + list(self.critic_target.buffers())
        self.log_alpha = torch.nn.Parameter(torch.tensor(math.log(config.alpha), device=self.device))
        self.target_entropy = -float(act_dim) if config.target_entropy is None else config.target_entropy

        # fused: one kernel per optimizer step; capturable keeps Adam's step count on the GPU for graphs.
        adam = dict(lr=config.lr, betas=(config.adam_beta1, 0.999), fused=True, capturable=config.cuda_graph)
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), **adam)
        self.critic_optimizer = torch.optim.Adam(self.critic.parameters(), **adam)
        # Present even with a fixed temperature (then never stepped), so every agent has the same parts.
        self.alpha_optimizer = torch.optim.Adam([self.log_alpha], **adam)

        self.num_updates = 0
        self.actor_frozen = False  # critic-only updates (set_actor_frozen)
        self.anchor: Actor | None = None  # a frozen policy the actor is held near (set_anchor)
        self.anchor_holds_temperature = False  # while anchored, the temperature takes no step (set_anchor)
        self.anchor_weight = torch.zeros((), device=self.device)  # a tensor: a captured graph reads its value
        self.clone_rows = 0  # the batch's first rows that are demonstrations, cloned by the actor (set_cloning)
        self.clone_weight = torch.zeros((), device=self.device)
        self._metric_sums = torch.zeros(len(METRIC_NAMES), device=self.device)
        self._critic_metric_rows = torch.tensor([METRIC_NAMES.index(n) for n in CRITIC_METRICS], device=self.device)
        self._metric_count = 0
        self._actor_metric_count = 0  # updates with an actor step since metrics() (fewer with policy_delay)
        self.discard_graph()

    @classmethod
    def for_spaces(cls, observation_space: gym.Space, action_space: gym.Space, config: SACConfig | None = None) -> SAC:
        """An agent for a Gymnasium env with flat Box observations and a bounded Box action space."""
        for name, space in (("observation", observation_space), ("action", action_space)):
            if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
                raise ValueError(f"SAC needs a 1-D Box {name} space; got {space}")
        if not (np.isfinite(action_space.low).all() and np.isfinite(action_space.high).all()):
            raise ValueError(f"SAC needs a bounded action space; got {action_space}")
        return cls(observation_space.shape[0], action_space.shape[0], config, action_space.low, action_space.high)

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.detach().exp()

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Actions for one observation [obs_dim] or a batch [n, obs_dim], as float32 numpy."""
        with torch.inference_mode():  # cheaper than no_grad: this runs once per env step
            obs_t = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
            single = obs_t.ndim == 1
            if single:
                obs_t = obs_t.unsqueeze(0)
            action = self.actor.deterministic(obs_t) if deterministic else self.actor.explore(obs_t)
            action = action.cpu().numpy()
        return action[0] if single else action

    def set_learning_rate(self, lr: float) -> None:
        """Set the learning rate of all three optimizers (the train loop follows SACConfig.learning_rate).

        A captured CUDA graph replays the rate it was captured with, so a new rate discards the graph; it
        is captured again after a few eager updates.
        """
        if self._graph is not None and lr != self.critic_optimizer.param_groups[0]["lr"]:
            self.discard_graph()
        for optimizer in (self.actor_optimizer, self.critic_optimizer, self.alpha_optimizer):
            for group in optimizer.param_groups:
                group["lr"] = lr

    def set_actor_frozen(self, frozen: bool) -> None:
        """While frozen, updates train the critic alone: the actor and temperature keep their weights and
        Adam state (a policy-only transfer's critic warm-up). A captured CUDA graph is discarded on a change."""
        if frozen != self.actor_frozen:
            self.discard_graph()
        self.actor_frozen = frozen

    def set_anchor(self, actor: Actor | None, holds_temperature: bool = False) -> None:
        """Hold the actor near a frozen copy of ``actor`` (a policy-only transfer's source): the actor loss
        gains anchor_weight x mean|Q| x KL(anchor || actor) (anchored_actor_loss); None removes it. With
        ``holds_temperature`` the temperature stays where it is while the anchor is set: the KL then sets the
        policy's entropy, and a learned temperature would fall without bound below a target it cannot reach."""
        self.discard_graph()
        self.anchor = None if actor is None else copy.deepcopy(actor).requires_grad_(False).to(self.device)
        self.anchor_holds_temperature = holds_temperature

    def set_anchor_weight(self, weight: float) -> None:
        """The anchor's weight from the next update on (the train loop follows transfer.anchor_steps/_final)."""
        self.anchor_weight.fill_(weight)

    def set_cloning(self, rows: int, weight: float) -> None:
        """Clone the demonstrations in the first ``rows`` rows of every batch: the actor loss gains weight x
        mean|Q| x the squared distance of its deterministic action to theirs (cloned_actor_loss); rows=0 or
        weight=0 removes the term."""
        if rows < 0 or weight < 0:
            raise ValueError(f"set_cloning needs rows >= 0 and weight >= 0, got rows={rows}, weight={weight}")
        self.discard_graph()
        self.clone_rows = rows if weight > 0 else 0
        self.clone_weight.fill_(weight)

    def update(self, batch: Batch) -> None:
        """One gradient step on every network; with ``cuda_graph`` a replay of the captured step."""
        if self.config.cuda_graph:
            self._update_graphed(batch)
        else:
            self._update(batch)
        self._metric_count += 1
        self._actor_metric_count += self._actor_steps_now()
        self.num_updates += 1

    def _actor_steps_now(self) -> bool:
        """Whether this update steps the actor and temperature: every policy_delay-th one (the 3rd, 6th, ...)."""
        return (self.num_updates + 1) % self.config.policy_delay == 0

    def _update(self, batch: Batch) -> None:
        cfg = self.config
        alpha = self.alpha

        # Critic: regress both Q networks on the soft target from the Polyak-averaged critic; with crossq, from
        # the critic itself: (s, a) and (s', a') go through it as one batch, normalised by the same batch
        # statistics, and the target from the (s', a') half is held constant.
        with torch.no_grad():
            next_action, next_log_prob = self.actor.sample(batch.next_obs)
        if cfg.crossq:
            both = self.critic(torch.cat([batch.obs, batch.next_obs]), torch.cat([batch.actions, next_action]),
                               train=True)
            q, next_q = both.chunk(2, dim=-1)
        else:
            with torch.no_grad():
                next_q = self.critic_target(batch.next_obs, next_action)
            q = self.critic(batch.obs, batch.actions)
        with torch.no_grad():
            target = td_target(batch.rewards, batch.dones, next_q, next_log_prob, alpha, cfg.gamma)
        loss_q = critic_loss(q, target)
        clear_grads(self._critic_params)
        loss_q.backward()
        adam_step(self.critic_optimizer)

        # Actor, through the just-updated critic, whose weights need no gradient here; and the temperature,
        # toward the target entropy from the same actions. The two losses share no parameters (alpha is
        # detached in one, log pi in the other), so one backward pass serves both.
        # A frozen actor still computes its losses, for the metrics, but takes no step.
        actor_steps = self._actor_steps_now()
        if actor_steps:
            with torch.set_grad_enabled(not self.actor_frozen):
                mean, log_std = self.actor(batch.obs)
                action, log_prob = self.actor.sample_from(mean, log_std)
                q_pi = self.critic(batch.obs, action, detach_params=True)
                loss_pi = actor_loss(log_prob, q_pi, alpha)
                if self.anchor is not None:
                    with torch.no_grad():
                        anchor_mean, anchor_log_std = self.anchor(batch.obs)
                    kl = anchor_kl(mean, log_std, anchor_mean, anchor_log_std)
                    loss_pi = anchored_actor_loss(loss_pi, q_pi, kl, self.anchor_weight)
                if self.clone_rows:
                    loss_pi = cloned_actor_loss(loss_pi, q_pi, self.actor, mean, batch.actions[:self.clone_rows],
                                                self.clone_weight)
                loss_alpha = temperature_loss(self.log_alpha, log_prob, self.target_entropy)
            if not self.actor_frozen:
                learn_alpha = cfg.learn_alpha and not (self.anchor is not None and self.anchor_holds_temperature)
                clear_grads(self._actor_params + [self.log_alpha])
                (loss_pi + loss_alpha if learn_alpha else loss_pi).backward()
                adam_step(self.actor_optimizer)
                if learn_alpha:
                    adam_step(self.alpha_optimizer)

        polyak_update(self._polyak_target, self._polyak_online, cfg.tau)

        with torch.no_grad():
            if actor_steps:
                self._metric_sums += torch.stack([loss_q, loss_pi, loss_alpha, alpha, q.mean(), -log_prob.mean()])
            else:
                self._metric_sums.index_add_(0, self._critic_metric_rows, torch.stack([loss_q, alpha, q.mean()]))

    def metrics(self) -> dict[str, float]:
        """Means over the updates since the last call (one host sync), the update count and learning rate.
        With policy_delay, the actor's metrics average over its steps, and are left out while it took none."""
        counters = {"updates": float(self.num_updates), "lr": float(self.critic_optimizer.param_groups[0]["lr"])}
        if self._metric_count == 0:
            return counters
        counts = [self._metric_count if name in CRITIC_METRICS else self._actor_metric_count for name in METRIC_NAMES]
        sums = self._metric_sums.tolist()
        self._metric_sums.zero_()
        self._metric_count = self._actor_metric_count = 0
        return {**{name: s / n for name, s, n in zip(METRIC_NAMES, sums, counts) if n}, **counters}
