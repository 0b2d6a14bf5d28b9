"""The actor (tanh-squashed Gaussian) and the twin Q critic (both Q networks in one module), whose layers may
be layer-normalised (RLPD's critic) or batch-renormalised (CrossQ's critic)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

# SB3's bounds: wide enough never to bind in practice, tight enough that exp() stays finite.
LOG_STD_MIN = -20.0
LOG_STD_MAX = 2.0
_LOG_2 = math.log(2.0)
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
LAYER_NORM_EPS = 1e-6  # flax's nn.LayerNorm default, which RLPD's critic uses
# CrossQ's batch renormalisation constants (adityab/CrossQ, sbx/sac/policies.py and train.py).
RENORM_MOMENTUM = 0.99  # running statistics <- 0.99 running + 0.01 batch
RENORM_EPS = 1e-3
RENORM_R_MAX, RENORM_D_MAX = 3.0, 5.0
RENORM_WARMUP = 100_000  # training-mode calls of plain batch normalisation before the renormalisation starts


def mlp(in_dim: int, hidden_sizes: Sequence[int], out_dim: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in hidden_sizes:
        # In place: a matmul's backward needs its inputs, not its output, so the output can be reused.
        layers += [nn.Linear(in_dim, width), nn.ReLU(inplace=True)]
        in_dim = width
    layers.append(nn.Linear(in_dim, out_dim))
    return nn.Sequential(*layers)


class SquashedGaussian(nn.Module):
    """pi(a|s) = affine(tanh(N(mean(s), std(s)))), mapped onto the action box [low, high].

    Subclasses say how observations become the Gaussian's mean and log-std (``forward``); sampling,
    log-probabilities and squashing live here once, for one agent's actor and a population's alike.
    """

    def __init__(self, act_dim: int, action_low: torch.Tensor, action_high: torch.Tensor) -> None:
        super().__init__()
        # The bounds belong to the env the agent is built for, not to a checkpoint: not persistent.
        scale = (action_high - action_low) / 2.0
        self.register_buffer("action_scale", scale.float(), persistent=False)
        self.register_buffer("action_bias", ((action_high + action_low) / 2.0).float(), persistent=False)
        # Constant part of log pi: the Gaussian's normaliser and the Jacobian of the affine map.
        self.log_prob_offset = act_dim * (_HALF_LOG_2PI + 2.0 * _LOG_2) + float(torch.log(scale).sum())

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action and its log-probability (shape [batch])."""
        return self.sample_from(*self(obs))

    def sample_from(self, mean: torch.Tensor, log_std: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """`sample` from the Gaussian's mean and log-std already computed (the anchored actor loss needs them too).

        Written by hand: torch.distributions' TransformedDistribution costs about 4x more here.
        """
        noise = torch.randn_like(mean)
        pre_tanh = torch.addcmul(mean, log_std.exp(), noise)
        # log pi = log N(u; mean, std) - sum log(1 - tanh(u)^2), and log(1 - tanh(u)^2) is
        # 2 (log 2 - u - softplus(-2u)), which stays finite where tanh(u) rounds to +-1. The Gaussian's
        # -noise^2 / 2 is one fused multiply-add; the constants are one subtraction after the sum.
        log_prob = (2.0 * (pre_tanh + F.softplus(-2.0 * pre_tanh)) - log_std).addcmul_(noise, noise, value=-0.5)
        log_prob = log_prob.sum(-1) - self.log_prob_offset
        return self.squash(pre_tanh), log_prob

    def explore(self, obs: torch.Tensor) -> torch.Tensor:
        """The action `sample` would draw (same noise), without its log-probability: for acting."""
        mean, log_std = self(obs)
        pre_tanh = torch.addcmul(mean, log_std.exp(), torch.randn_like(mean))
        return self.squash(pre_tanh)

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        """The squashed mean: the action to evaluate with."""
        return self.squash(self(obs)[0])

    def squash(self, pre_tanh: torch.Tensor) -> torch.Tensor:
        """A Gaussian draw (or its mean) as an action: tanh, then onto the action box."""
        return torch.tanh(pre_tanh) * self.action_scale + self.action_bias


class Actor(SquashedGaussian):
    """The policy as one MLP whose head gives mean and log-std."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden_sizes: Sequence[int],
        action_low: torch.Tensor,
        action_high: torch.Tensor,
    ) -> None:
        super().__init__(act_dim, action_low, action_high)
        # One head for mean and log-std: one matmul instead of two.
        self.net = mlp(obs_dim, hidden_sizes, 2 * act_dim)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log-std of the Gaussian before the squashing."""
        mean, log_std = self.net(obs).chunk(2, dim=-1)
        return mean, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)


class BatchRenorm(nn.Module):
    """Batch renormalisation (Ioffe 2017) of [num_q, batch, features] activations over the batch axis, with a
    learned scale and shift and running statistics of its own for each of the ``num_q`` networks.

    In training mode (``train=True``) the batch's statistics normalise, corrected towards the running ones by
    r and d (held constant in the backward pass, clipped to CrossQ's r_max and d_max), and the running
    statistics move towards the batch's; for the first RENORM_WARMUP training calls r = 1 and d = 0, which is
    plain batch normalisation. Otherwise the running statistics normalise, and nothing changes.
    """

    def __init__(self, num_q: int, features: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.ones(num_q, 1, features))
        self.bias = nn.Parameter(torch.zeros(num_q, 1, features))
        self.register_buffer("running_mean", torch.zeros(num_q, 1, features))
        self.register_buffer("running_var", torch.ones(num_q, 1, features))
        # A float tensor: exact to 2^24 calls, and the target critic's Polyak step (lerp) can copy it.
        self.register_buffer("steps", torch.zeros(()))

    def forward(self, x: torch.Tensor, train: bool, detach_params: bool = False) -> torch.Tensor:
        if train:
            # flax's fast biased variance, E[x^2] - E[x]^2: torch's var over a middle axis is ~100x slower here.
            mean = x.mean(1, keepdim=True)
            var = ((x * x).mean(1, keepdim=True) - mean * mean).clamp_min(0.0)
            std = (var + RENORM_EPS).sqrt()
            with torch.no_grad():
                running_std = (self.running_var + RENORM_EPS).sqrt()
                warm = (self.steps >= RENORM_WARMUP).float()  # a tensor: no host sync in the update
                r = (std / running_std).clamp_(1.0 / RENORM_R_MAX, RENORM_R_MAX) * warm + (1.0 - warm)
                d = ((mean - self.running_mean) / running_std).clamp_(-RENORM_D_MAX, RENORM_D_MAX) * warm
                self.running_mean.lerp_(mean, 1.0 - RENORM_MOMENTUM)
                self.running_var.lerp_(var, 1.0 - RENORM_MOMENTUM)
                self.steps += 1
            scale = r / std  # (x - mean) / std * r + d = x * scale + shift
            shift = d - mean * scale
        else:
            scale = torch.rsqrt(self.running_var + RENORM_EPS)
            shift = -self.running_mean * scale
        # Per-feature factors folded first, so that the [num_q, batch, features] tensor sees a single op.
        weight, bias = _detached(self.weight, detach_params), _detached(self.bias, detach_params)
        return torch.addcmul(bias + shift * weight, x, scale * weight)


class TwinQ(nn.Module):
    """Q1(s, a) and Q2(s, a), their weights stacked on a leading axis of 2 so that each layer is one
    batched matmul, ``baddbmm(bias, x, W)`` with W laid out [2, in, out]. A population of K agents
    stacks its members' pairs the same way (``num_q`` = 2K, member k's pair at 2k and 2k + 1).

    The first layer's weight is kept as two blocks, the observation rows and the action rows: the actor
    loss needs dQ/da only, and with the blocks apart its backward pass never touches the observation
    rows. The output layer is a multiply-and-sum, as a batched matmul with one output column is about
    10x slower on the CPU. Initialised like nn.Linear (uniform in +-1/sqrt(fan_in)), each network on its own.

    ``layer_norm``: each hidden layer is matmul, LayerNorm (learned scale and shift), ReLU, as RLPD's critic.
    ``batch_renorm``: CrossQ's critic: the inputs and each hidden layer's output (after its ReLU) are batch-
    renormalised (`BatchRenorm`; the observation and action features apart, as the first layer keeps them).
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden_sizes: Sequence[int], num_q: int = 2,
                 layer_norm: bool = False, batch_renorm: bool = False) -> None:
        super().__init__()
        self.num_q = num_q
        widths = list(hidden_sizes)
        in_dim = obs_dim + act_dim
        self.obs_weight = _uniform(in_dim, self.num_q, obs_dim, widths[0])
        self.act_weight = _uniform(in_dim, self.num_q, act_dim, widths[0])
        self.in_bias = _uniform(in_dim, self.num_q, 1, widths[0])
        pairs = list(zip(widths[:-1], widths[1:]))
        self.hidden_weights = nn.ParameterList([_uniform(a, self.num_q, a, b) for a, b in pairs])
        self.hidden_biases = nn.ParameterList([_uniform(a, self.num_q, 1, b) for a, b in pairs])
        self.out_weight = _uniform(widths[-1], self.num_q, 1, widths[-1])  # one row per network
        self.out_bias = _uniform(widths[-1], self.num_q, 1)
        self.layer_norm, self.batch_renorm = layer_norm, batch_renorm
        if layer_norm:  # one scale and shift per hidden layer, initialised to the identity
            self.norm_weights = nn.ParameterList([nn.Parameter(torch.ones(num_q, 1, w)) for w in widths])
            self.norm_biases = nn.ParameterList([nn.Parameter(torch.zeros(num_q, 1, w)) for w in widths])
        if batch_renorm:
            self.obs_norm, self.act_norm = BatchRenorm(num_q, obs_dim), BatchRenorm(num_q, act_dim)
            self.hidden_norms = nn.ModuleList([BatchRenorm(num_q, w) for w in widths])

    def forward(self, obs: torch.Tensor, action: torch.Tensor, detach_params: bool = False,
                train: bool = False) -> torch.Tensor:
        """Both Q values, shape [2, batch]; ``obs`` and ``action`` are [batch, dim], or [num_q, batch, dim]
        when each network gets its own inputs (a population).

        ``detach_params=True`` lets gradients reach the action but not the weights: the actor loss needs
        no critic weight gradients, and skipping them saves about a tenth of the update's work.
        ``train=True`` normalises a batch-renormalised critic by this batch's statistics and updates its
        running ones (the critic loss); otherwise the running statistics normalise. Without
        ``batch_renorm`` it changes nothing.
        """

        def use(p: torch.Tensor) -> torch.Tensor:
            return _detached(p, detach_params)

        obs, action = obs.expand(self.num_q, -1, -1), action.expand(self.num_q, -1, -1)
        if self.batch_renorm:
            obs, action = self.obs_norm(obs, train, detach_params), self.act_norm(action, train, detach_params)
        # In place where autograd allows it (a matmul's backward needs its inputs, not its output):
        # each saves writing a fresh [2, batch, width] tensor.
        x = torch.baddbmm(use(self.in_bias), obs, use(self.obs_weight)).baddbmm_(action, use(self.act_weight))
        x = self._activate(x, 0, detach_params, train)
        for layer, (weight, bias) in enumerate(zip(self.hidden_weights, self.hidden_biases), start=1):
            x = self._activate(torch.baddbmm(use(bias), x, use(weight)), layer, detach_params, train)
        return (x * use(self.out_weight)).sum(-1) + use(self.out_bias)

    def _activate(self, x: torch.Tensor, layer: int, detach_params: bool, train: bool) -> torch.Tensor:
        """ReLU of hidden layer ``layer``'s matmul: with its LayerNorm before, or its BatchRenorm after."""
        if self.layer_norm:
            normed = F.layer_norm(x, x.shape[-1:], eps=LAYER_NORM_EPS)
            x = torch.addcmul(_detached(self.norm_biases[layer], detach_params), normed,
                              _detached(self.norm_weights[layer], detach_params))
        x = x.relu_()
        if self.batch_renorm:
            x = self.hidden_norms[layer](x, train, detach_params)
        return x


def _detached(p: torch.Tensor, detach: bool) -> torch.Tensor:
    return p.detach() if detach else p


def _uniform(fan_in: int, *shape: int) -> nn.Parameter:
    bound = 1.0 / math.sqrt(fan_in)
    return nn.Parameter(torch.empty(*shape).uniform_(-bound, bound))
