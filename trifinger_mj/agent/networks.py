"""The actor (tanh-squashed Gaussian) and the twin Q critic (both Q networks in one module)."""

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
        """A reparameterised action and its log-probability (shape [batch]).

        Written by hand: torch.distributions' TransformedDistribution costs about 4x more here.
        """
        mean, log_std = self(obs)
        noise = torch.randn_like(mean)
        pre_tanh = torch.addcmul(mean, log_std.exp(), noise)
        # log pi = log N(u; mean, std) - sum log(1 - tanh(u)^2), and log(1 - tanh(u)^2) is
        # 2 (log 2 - u - softplus(-2u)), which stays finite where tanh(u) rounds to +-1. The Gaussian's
        # -noise^2 / 2 is one fused multiply-add; the constants are one subtraction after the sum.
        log_prob = (2.0 * (pre_tanh + F.softplus(-2.0 * pre_tanh)) - log_std).addcmul_(noise, noise, value=-0.5)
        log_prob = log_prob.sum(-1) - self.log_prob_offset
        action = torch.tanh(pre_tanh) * self.action_scale + self.action_bias
        return action, log_prob

    def explore(self, obs: torch.Tensor) -> torch.Tensor:
        """The action `sample` would draw (same noise), without its log-probability: for acting."""
        mean, log_std = self(obs)
        pre_tanh = torch.addcmul(mean, log_std.exp(), torch.randn_like(mean))
        return torch.tanh(pre_tanh) * self.action_scale + self.action_bias

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        """The squashed mean: the action to evaluate with."""
        mean, _ = self(obs)
        return torch.tanh(mean) * self.action_scale + self.action_bias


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


class TwinQ(nn.Module):
    """Q1(s, a) and Q2(s, a), their weights stacked on a leading axis of 2 so that each layer is one
    batched matmul, ``baddbmm(bias, x, W)`` with W laid out [2, in, out]. A population of K agents
    stacks its members' pairs the same way (``num_q`` = 2K, member k's pair at 2k and 2k + 1).

    The first layer's weight is kept as two blocks, the observation rows and the action rows: the actor
    loss needs dQ/da only, and with the blocks apart its backward pass never touches the observation
    rows. The output layer is a multiply-and-sum, as a batched matmul with one output column is about
    10x slower on the CPU. Initialised like nn.Linear (uniform in +-1/sqrt(fan_in)), each network on its own.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden_sizes: Sequence[int], num_q: int = 2) -> None:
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

    def forward(self, obs: torch.Tensor, action: torch.Tensor, detach_params: bool = False) -> torch.Tensor:
        """Both Q values, shape [2, batch]; ``obs`` and ``action`` are [batch, dim], or [num_q, batch, dim]
        when each network gets its own inputs (a population).

        ``detach_params=True`` lets gradients reach the action but not the weights: the actor loss needs
        no critic weight gradients, and skipping them saves about a tenth of the update's work.
        """

        def use(p: torch.Tensor) -> torch.Tensor:
            return p.detach() if detach_params else p

        obs, action = obs.expand(self.num_q, -1, -1), action.expand(self.num_q, -1, -1)
        # In place where autograd allows it (a matmul's backward needs its inputs, not its output):
        # each saves writing a fresh [2, batch, width] tensor.
        x = torch.baddbmm(use(self.in_bias), obs, use(self.obs_weight))
        x = x.baddbmm_(action, use(self.act_weight)).relu_()
        for weight, bias in zip(self.hidden_weights, self.hidden_biases):
            x = torch.baddbmm(use(bias), x, use(weight)).relu_()
        return (x * use(self.out_weight)).sum(-1) + use(self.out_bias)


def _uniform(fan_in: int, *shape: int) -> nn.Parameter:
    bound = 1.0 / math.sqrt(fan_in)
    return nn.Parameter(torch.empty(*shape).uniform_(-bound, bound))
