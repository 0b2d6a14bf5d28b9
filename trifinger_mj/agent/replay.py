"""A preallocated ring buffer of float32 tensors on the agent's device, sampled with its own generator, which
can store n-step returns instead of single transitions."""

from __future__ import annotations

from collections import deque
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch


class Batch(NamedTuple):
    obs: torch.Tensor  # [B, obs_dim]
    actions: torch.Tensor  # [B, act_dim]
    rewards: torch.Tensor  # [B]
    next_obs: torch.Tensor  # [B, obs_dim]
    # [B], 1.0 where the target must not bootstrap. A k-step return that bootstraps holds 1 - gamma^(k-1), so
    # that the TD target's gamma (1 - done) is its discount gamma^k (0.0 for a one-step transition).
    dones: torch.Tensor


class ReplayBuffer:
    """Transitions (s, a, r, s', done) in preallocated arrays; the oldest are overwritten when full.

    ``done`` is what the TD target masks. By default it is ``terminated`` only, so an episode cut by a
    time limit still bootstraps from s' (the state is not terminal, the clock just ran out). With
    ``timeout_as_terminal=True`` truncation masks too, which is what CausalWorld's baseline did.
    Memory: 4 * capacity * (2 * obs_dim + act_dim + 2) bytes; ``nbytes`` reports it.

    With ``n_step`` > 1 each stored row is an n-step transition (s_t, a_t, sum_i gamma^i r_(t+i), s_(t+k), done)
    over the k = n steps from t, or fewer where the episode ended (terminated or truncated) first; ``done``
    holds 1 - gamma^(k-1) where it bootstraps (see Batch), so the agent's TD target needs no change. The last
    n - 1 transitions wait in a window until their n steps are known, and an episode's end writes them all,
    so no row spans two episodes. Transitions then come one at a time, in the order one env made them.
    """

    def __init__(
        self,
        capacity: int,
        obs_dim: int,
        act_dim: int,
        device: torch.device | str = "cpu",
        timeout_as_terminal: bool = False,
        seed: int | None = None,
        n_step: int = 1,
        gamma: float | None = None,
    ) -> None:
        if capacity <= 0:
            raise ValueError(f"ReplayBuffer capacity={capacity!r} is invalid: it must be a positive integer")
        if type(n_step) is not int or n_step < 1:
            raise ValueError(f"ReplayBuffer n_step={n_step!r} is invalid: it must be a positive integer")
        if n_step > 1 and not (isinstance(gamma, (int, float)) and 0.0 <= gamma < 1.0):
            raise ValueError(f"ReplayBuffer gamma={gamma!r} is invalid: n_step={n_step} needs the discount, "
                             "a number with 0 <= gamma < 1")
        self.capacity = capacity
        self.n_step, self.gamma = n_step, gamma
        # n_step > 1: the newest transitions, (obs, action, reward, next_obs, terminated, truncated), as numpy.
        self._window: deque[tuple[np.ndarray, np.ndarray, float, np.ndarray, bool, bool]] = deque()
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
        With n_step > 1 it takes one transition at a time.
        """
        if self.n_step > 1:
            self._add_to_window(obs, action, reward, next_obs, terminated, truncated)
            return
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
        host = self._host
        # numpy would broadcast a wrong-sized row silently (a [1] next_obs fills the whole row).
        for name, value in (("actions", action), ("rewards", reward), ("next_obs", next_obs)):
            if tuple(np.shape(value)) != host[name].shape[1:]:
                raise ValueError(f"ReplayBuffer.add: {name} has shape {list(np.shape(value))}; "
                                 f"expected {list(host[name].shape[1:])} for one transition")
        self._write_row(obs, action, reward, next_obs, float(terminated or (self.timeout_as_terminal and truncated)))

    def _write_row(self, obs, action, reward, next_obs, done: float) -> None:
        """One row at the write position: through the numpy views on the CPU, as tensors elsewhere."""
        pos = self.pos
        if self._host is not None:
            for name, value in zip(Batch._fields, (obs, action, reward, next_obs, done)):
                self._host[name][pos] = value
        else:
            for name, value in zip(Batch._fields, (obs, action, reward, next_obs, done)):
                getattr(self, name)[pos] = torch.as_tensor(value, dtype=torch.float32, device=self.device)
        self.pos = (pos + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def _add_to_window(self, obs, action, reward, next_obs, terminated, truncated) -> None:
        """Hold the transition until its n-step return is known; write the rows that now are."""
        row = []
        for name, value in (("obs", obs), ("actions", action), ("rewards", reward), ("next_obs", next_obs),
                            ("terminated", terminated), ("truncated", truncated)):
            # A copy (np.array copies): an env may hand the same array back, changed, at the next step.
            array = np.array(value.cpu() if isinstance(value, torch.Tensor) else value, dtype=np.float32)
            expected = getattr(self, "dones" if name in ("terminated", "truncated") else name).shape[1:]
            if array.shape != expected:
                raise ValueError(f"ReplayBuffer.add: {name} has shape {list(array.shape)}; with n_step="
                                 f"{self.n_step} it takes one transition at a time, {name} {list(expected)}")
            row.append(array)
        obs, action, reward, next_obs, terminated, truncated = row
        self._window.append((obs, action, float(reward), next_obs, bool(terminated), bool(truncated)))
        if terminated or truncated:  # the episode's last transitions: each return ends here
            while self._window:
                self._write_oldest()
        elif len(self._window) == self.n_step:
            self._write_oldest()

    def _write_oldest(self) -> None:
        """The window's oldest transition as a k-step one over the whole window (k = its length)."""
        window, gamma = self._window, self.gamma
        obs, action = window[0][:2]
        _, _, _, next_obs, terminated, truncated = window[-1]
        ret = sum(gamma**i * step[2] for i, step in enumerate(window))
        ends = terminated or (self.timeout_as_terminal and truncated)
        self._write_row(obs, action, ret, next_obs, 1.0 if ends else 1.0 - gamma ** (len(window) - 1))
        window.popleft()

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
        """The filled part of the buffer, its write position, its sampler and (n_step > 1) the transitions
        still waiting for their n steps, as plain tensors, ints and floats."""
        columns = zip(*self._window) if self._window else [()] * 6
        window = {name: torch.as_tensor(np.array(values, dtype=np.float32)).reshape(-1, *shape)
                  for (name, shape), values in zip(self._window_shapes().items(), columns)}
        return {
            **{name: array[: self.size].cpu() for name, array in self._arrays().items()},
            "capacity": self.capacity,
            "pos": self.pos,
            "size": self.size,
            "generator": self.generator.get_state(),
            "n_step": self.n_step,
            "gamma": self.gamma,
            "window": window,
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore a state_dict(); raises ValueError, leaving the buffer as it was, if it does not fit.

        A state of another capacity (a resumed run whose length changed) is loaded in the order its
        transitions were added, keeping the newest ``capacity`` of them. Its rows keep the returns they were
        stored with (a state saved before n_step existed holds one-step ones); its waiting transitions are
        restored where n_step is this buffer's, else dropped (at most n_step - 1 of them).
        """
        size, pos, capacity = state["size"], state["pos"], state["capacity"]
        saved_n, saved_gamma = state.get("n_step", 1), state.get("gamma")
        if saved_n > 1 and self.gamma is not None and saved_gamma != self.gamma:
            raise ValueError(f"replay state holds {saved_n}-step returns discounted with gamma={saved_gamma}; "
                             f"this buffer's gamma is {self.gamma}")
        window = state.get("window") if saved_n == self.n_step else None
        for name, shape in self._window_shapes().items() if window else ():
            if window[name].ndim != len(shape) + 1 or tuple(window[name].shape[1:]) != shape \
                    or len(window[name]) != len(window["obs"]) or len(window["obs"]) >= self.n_step:
                raise ValueError(f"replay state's waiting {name!r} has shape {list(window[name].shape)}; this "
                                 f"buffer needs [m{''.join(f', {d}' for d in shape)}] with m < n_step={self.n_step}")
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
        self._window.clear()
        columns = [window[name] for name in self._window_shapes()] if window else []
        for obs, action, reward, next_obs, terminated, truncated in zip(*columns):
            self._window.append((obs.numpy(), action.numpy(), float(reward), next_obs.numpy(), bool(terminated),
                                 bool(truncated)))

    def _arrays(self) -> dict[str, torch.Tensor]:
        return {name: getattr(self, name) for name in Batch._fields}

    def _window_shapes(self) -> dict[str, tuple[int, ...]]:
        """The row shape of each column of the waiting transitions, in the window's tuple order."""
        obs, act = tuple(self.obs.shape[1:]), tuple(self.actions.shape[1:])
        return {"obs": obs, "actions": act, "rewards": (), "next_obs": obs, "terminated": (), "truncated": ()}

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


REPLAY_KEYS = ("obs", "actions", "rewards", "next_obs", "dones", "capacity", "pos", "size", "generator")


def read_replay_state(path: str | Path, mmap: bool = False) -> dict:
    """A ReplayBuffer.state_dict() saved with torch.save; ValueError naming the file if it is damaged (cut
    short, foreign bytes, or not a replay buffer). With `mmap` the arrays are mapped, not read: a cheap check
    of the file's structure before a run commits to resuming from it."""
    try:
        state = torch.load(path, map_location="cpu", weights_only=True, mmap=mmap)
    except FileNotFoundError:
        raise
    except Exception as err:  # torch raises several types for a truncated or foreign file
        reason = str(err).splitlines()[0].split(". ")[0] if str(err) else type(err).__name__
        raise ValueError(f"{path} is not a readable replay buffer ({reason})") from None
    missing = [key for key in REPLAY_KEYS if not isinstance(state, dict) or key not in state]
    if missing:
        raise ValueError(f"{path} is not a replay buffer (no {', '.join(map(repr, missing))})")
    return state
