"""A preallocated ring buffer of float32 tensors on the agent's device, sampled with its own generator."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch


class Batch(NamedTuple):
    obs: torch.Tensor  # [B, obs_dim]
    actions: torch.Tensor  # [B, act_dim]
    rewards: torch.Tensor  # [B]
    next_obs: torch.Tensor  # [B, obs_dim]
    dones: torch.Tensor  # [B], 1.0 where the target must not bootstrap


class ReplayBuffer:
    """Transitions (s, a, r, s', done) in preallocated arrays; the oldest are overwritten when full.

    ``done`` is what the TD target masks. By default it is ``terminated`` only, so an episode cut by a
    time limit still bootstraps from s' (the state is not terminal, the clock just ran out). With
    ``timeout_as_terminal=True`` truncation masks too, which is what CausalWorld's baseline did.
    Memory: 4 * capacity * (2 * obs_dim + act_dim + 2) bytes; ``nbytes`` reports it.
    """

    def __init__(
        self,
        capacity: int,
        obs_dim: int,
        act_dim: int,
        device: torch.device | str = "cpu",
        timeout_as_terminal: bool = False,
        seed: int | None = None,
    ) -> None:
        if capacity <= 0:
            raise ValueError(f"ReplayBuffer capacity={capacity!r} is invalid: it must be a positive integer")
        self.capacity = capacity
        self.device = torch.device(device)
        self.timeout_as_terminal = timeout_as_terminal
        self.obs = torch.zeros(capacity, obs_dim, dtype=torch.float32, device=self.device)
        self.actions = torch.zeros(capacity, act_dim, dtype=torch.float32, device=self.device)
        self.rewards = torch.zeros(capacity, dtype=torch.float32, device=self.device)
        self.next_obs = torch.zeros(capacity, obs_dim, dtype=torch.float32, device=self.device)
        self.dones = torch.zeros(capacity, dtype=torch.float32, device=self.device)
        self.generator = torch.Generator(device=self.device)
        if seed is not None:
            self.generator.manual_seed(seed)
        self.pos = 0  # next slot to write
        self.size = 0  # filled slots
        # On the CPU, numpy views of the same memory: one env step's transition is written with numpy
        # indexing, about 10x cheaper than converting six values to tensors.
        self._host = {name: t.numpy() for name, t in self._arrays().items()} if self.device.type == "cpu" else None

    def __len__(self) -> int:
        return self.size

    @property
    def nbytes(self) -> int:
        return sum(t.nbytes for t in self._arrays().values())

    def add(
        self,
        obs: np.ndarray | torch.Tensor,
        action: np.ndarray | torch.Tensor,
        reward: float | np.ndarray | torch.Tensor,
        next_obs: np.ndarray | torch.Tensor,
        terminated: bool | np.ndarray | torch.Tensor,
        truncated: bool | np.ndarray | torch.Tensor,
    ) -> None:
        """Store one transition, or a batch of them with a leading axis (e.g. from a vector env).

        ``next_obs`` must be the observation the step really reached, also when the episode ended
        (not the first observation of the next episode, which some vector-env autoreset modes return).
        """
        if self._host is not None and isinstance(obs, np.ndarray) and obs.shape == self.obs.shape[1:]:
            self._add_one_on_host(obs, action, reward, next_obs, terminated, truncated)
            return
        done = self._as_rows("terminated", terminated)
        if self.timeout_as_terminal:
            done = torch.maximum(done, self._as_rows("truncated", truncated))
        columns = {
            "obs": self._as_rows("obs", obs),
            "actions": self._as_rows("actions", action),
            "rewards": self._as_rows("rewards", reward),
            "next_obs": self._as_rows("next_obs", next_obs),
            "dones": done,
        }
        n = columns["obs"].shape[0]
        if n > self.capacity:
            raise ValueError(f"cannot add {n} transitions at once to a buffer of capacity {self.capacity}")
        for name, values in columns.items():
            if values.shape[0] != n:
                raise ValueError(f"ReplayBuffer.add got {n} observations but {values.shape[0]} {name}")
        # At most two slices: up to the end of the ring, then from its start.
        first = min(n, self.capacity - self.pos)
        for name, values in columns.items():
            array = getattr(self, name)
            array[self.pos : self.pos + first] = values[:first]
            array[: n - first] = values[first:]
        self.pos = (self.pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def _add_one_on_host(self, obs, action, reward, next_obs, terminated, truncated) -> None:
        host, pos = self._host, self.pos
        # numpy would broadcast a wrong-sized row silently (a [1] next_obs fills the whole row).
        for name, value in (("actions", action), ("rewards", reward), ("next_obs", next_obs)):
            if tuple(np.shape(value)) != host[name].shape[1:]:
                raise ValueError(f"ReplayBuffer.add: {name} has shape {list(np.shape(value))}; "
                                 f"expected {list(host[name].shape[1:])} for one transition")
        host["obs"][pos] = obs
        host["actions"][pos] = action
        host["rewards"][pos] = reward
        host["next_obs"][pos] = next_obs
        host["dones"][pos] = float(terminated or (self.timeout_as_terminal and truncated))
        self.pos = (pos + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int) -> Batch:
        """Uniform with replacement; the indices are drawn on the buffer's device (no host sync)."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty ReplayBuffer")
        idx = torch.randint(self.size, (batch_size,), device=self.device, generator=self.generator)
        return Batch(*(array.index_select(0, idx) for array in self._arrays().values()))

    def sample_into(self, batch: Batch, row: int, start: int = 0, stop: int | None = None) -> None:
        """``sample(n)`` written into row ``row`` of a batch with a leading axis ([K, B, ...]), in place: a
        population's members each fill their own row of one batch; ``start:stop`` fills part of the row."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty ReplayBuffer")
        stop = batch.obs.shape[1] if stop is None else stop
        idx = torch.randint(self.size, (stop - start,), device=self.device, generator=self.generator)
        for array, out in zip(self._arrays().values(), batch):
            torch.index_select(array, 0, idx, out=out[row, start:stop])

    def state_dict(self) -> dict:
        """The filled part of the buffer, its write position and its sampler, as plain tensors and ints."""
        return {
            **{name: array[: self.size].cpu() for name, array in self._arrays().items()},
            "capacity": self.capacity,
            "pos": self.pos,
            "size": self.size,
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore a state_dict(); raises ValueError, leaving the buffer as it was, if it does not fit.

        A state of another capacity (a resumed run whose length changed) is loaded in the order its
        transitions were added, keeping the newest ``capacity`` of them.
        """
        size, pos, capacity = state["size"], state["pos"], state["capacity"]
        if not all(type(v) is int for v in (size, pos, capacity)) or not (0 <= size <= capacity and 0 <= pos < capacity):
            raise ValueError(f"replay state has capacity={capacity!r}, size={size!r} and pos={pos!r}; they must "
                             "be integers with 0 <= size <= capacity and 0 <= pos < capacity")
        for name, array in self._arrays().items():
            if tuple(state[name].shape) != (size, *array.shape[1:]):
                raise ValueError(
                    f"replay state {name!r} has shape {list(state[name].shape)}; "
                    f"this buffer needs {[size, *array.shape[1:]]} for its {size} transitions"
                )
        try:  # a bad generator state is rejected only when set: try it on a scratch generator first
            torch.Generator(device=self.device).set_state(state["generator"])
        except (RuntimeError, TypeError) as err:
            raise ValueError(f"replay state has an unusable sampler state: {err}") from err
        if capacity == self.capacity:
            for name, array in self._arrays().items():
                array[:size] = state[name].to(self.device)
            self.pos, self.size = pos, size
        else:
            kept = min(size, self.capacity)
            for name, array in self._arrays().items():
                oldest_first = torch.cat([state[name][pos:size], state[name][:pos]]) if size == capacity else state[name]
                array[:kept] = oldest_first[size - kept :].to(self.device)
            self.pos, self.size = kept % self.capacity, kept
        self.generator.set_state(state["generator"])

    def _arrays(self) -> dict[str, torch.Tensor]:
        return {name: getattr(self, name) for name in Batch._fields}

    def _as_rows(self, name: str, values: object) -> torch.Tensor:
        """One transition or a leading batch axis, as float32 rows shaped like the array ``name``."""
        row_shape = getattr(self, "dones" if name in ("terminated", "truncated") else name).shape[1:]
        tensor = torch.as_tensor(values, dtype=torch.float32, device=self.device)
        if tensor.shape == row_shape:
            return tensor.unsqueeze(0)
        if tensor.ndim != len(row_shape) + 1 or tensor.shape[1:] != row_shape:
            batched = "".join(f", {d}" for d in row_shape)
            raise ValueError(
                f"ReplayBuffer.add: {name} has shape {list(tensor.shape)}; "
                f"expected {list(row_shape)} for one transition or [n{batched}] for n of them"
            )
        return tensor


class MixedReplay:
    """Batches drawn from two buffers: ``fraction`` of every batch from ``offline`` (a transfer source's
    transitions, fixed) and the rest from ``online`` (this run's), as RLPD's symmetric sampling does at 0.5.
    ``fraction=None`` samples the union uniformly: each batch splits in proportion to the buffers' sizes.
    Each buffer draws its indices with its own generator."""

    def __init__(self, online: ReplayBuffer, offline: ReplayBuffer, fraction: float | None = 0.5) -> None:
        if fraction is not None and not 0.0 < fraction < 1.0:
            raise ValueError(f"MixedReplay fraction={fraction!r} is invalid: it must be None or 0 < fraction < 1")
        if len(offline) == 0:
            raise ValueError("MixedReplay needs a non-empty offline buffer")
        self.online, self.offline, self.fraction = online, offline, fraction

    def __len__(self) -> int:
        return len(self.online)

    def offline_count(self, batch_size: int) -> int:
        """How many of a batch's rows come from the offline buffer (all of them while the online one is empty)."""
        if len(self.online) == 0:
            return batch_size
        share = self.fraction if self.fraction is not None else len(self.offline) / (len(self.offline) + len(self.online))
        return min(max(round(share * batch_size), 0), batch_size)

    def sample(self, batch_size: int) -> Batch:
        n = self.offline_count(batch_size)
        parts = [b.sample(m) for b, m in ((self.offline, n), (self.online, batch_size - n)) if m]
        return parts[0] if len(parts) == 1 else Batch(*(torch.cat(cols) for cols in zip(*parts)))

    def sample_into(self, batch: Batch, row: int) -> None:
        batch_size = batch.obs.shape[1]
        n = self.offline_count(batch_size)
        if n:
            self.offline.sample_into(batch, row, 0, n)
        if n < batch_size:
            self.online.sample_into(batch, row, n, batch_size)
