"""The replay buffer: ring order, done masks for terminations and time-outs, seeded sampling, state."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from trifinger_mj.agent import ReplayBuffer

pytestmark = pytest.mark.unit


def add_steps(buffer: ReplayBuffer, start: int, count: int, terminated=False, truncated=False) -> None:
    """Transitions whose observation is filled with their step number, one at a time."""
    for step in range(start, start + count):
        buffer.add(np.full(3, step), np.full(2, -step), float(step), np.full(3, step + 1), terminated, truncated)


def test_single_and_batched_adds_fill_the_ring_in_order():
    buffer = ReplayBuffer(5, 3, 2)
    add_steps(buffer, 0, 2)
    buffer.add(np.arange(2, 6)[:, None].repeat(3, 1), np.zeros((4, 2)), np.arange(2, 6), np.zeros((4, 3)),
               np.zeros(4, bool), np.zeros(4, bool))
    # Six transitions into five slots: step 5 overwrote step 0.
    assert len(buffer) == 5 and buffer.pos == 1
    assert buffer.obs[:, 0].tolist() == [5, 1, 2, 3, 4]
    assert buffer.rewards.tolist() == [5, 1, 2, 3, 4]


def test_truncation_bootstraps_by_default_and_not_with_timeout_as_terminal():
    default, causalworld = ReplayBuffer(4, 3, 2), ReplayBuffer(4, 3, 2, timeout_as_terminal=True)
    for buffer in (default, causalworld):
        add_steps(buffer, 0, 1)
        add_steps(buffer, 1, 1, terminated=True)
        add_steps(buffer, 2, 1, truncated=True)
    assert default.dones[:3].tolist() == [0.0, 1.0, 0.0]
    assert causalworld.dones[:3].tolist() == [0.0, 1.0, 1.0]


def test_sampling_is_seeded_and_draws_only_filled_slots():
    a, b = ReplayBuffer(100, 3, 2, seed=7), ReplayBuffer(100, 3, 2, seed=7)
    for buffer in (a, b):
        add_steps(buffer, 0, 10)
    batch_a, batch_b = a.sample(64), b.sample(64)
    for x, y in zip(batch_a, batch_b):
        assert torch.equal(x, y)
    assert set(batch_a.obs[:, 0].tolist()) <= set(range(10))
    # Each sampled row is one transition: next_obs follows obs, the action mirrors it.
    assert torch.equal(batch_a.next_obs[:, 0], batch_a.obs[:, 0] + 1)
    assert torch.equal(batch_a.actions[:, 0], -batch_a.obs[:, 0])
    assert batch_a.rewards.shape == (64,) and batch_a.dones.shape == (64,)


def test_memory_is_four_bytes_per_float():
    buffer = ReplayBuffer(1000, 56, 9)
    assert buffer.nbytes == 4 * 1000 * (2 * 56 + 9 + 2)  # 1e6 transitions: 492 MB


def test_bad_shapes_are_named():
    buffer = ReplayBuffer(10, 3, 2)
    with pytest.raises(ValueError, match=r"obs has shape \[4\]; expected \[3\]"):
        buffer.add(np.zeros(4), np.zeros(2), 0.0, np.zeros(3), False, False)
    with pytest.raises(ValueError, match="got 2 observations but 1 actions"):
        buffer.add(np.zeros((2, 3)), np.zeros((1, 2)), np.zeros(2), np.zeros((2, 3)), np.zeros(2), np.zeros(2))
    with pytest.raises(ValueError, match="empty"):
        buffer.sample(1)


def test_state_dict_round_trip_through_a_weights_only_file(tmp_path):
    buffer = ReplayBuffer(8, 3, 2, seed=3)
    add_steps(buffer, 0, 11)
    buffer.sample(4)  # move the generator on
    torch.save(buffer.state_dict(), tmp_path / "replay.pt")
    restored = ReplayBuffer(8, 3, 2)
    restored.load_state_dict(torch.load(tmp_path / "replay.pt", weights_only=True))
    assert (restored.pos, len(restored)) == (buffer.pos, len(buffer))
    for x, y in zip(restored.sample(16), buffer.sample(16)):
        assert torch.equal(x, y)


def test_a_state_of_another_capacity_keeps_the_newest_transitions_in_order():
    buffer = ReplayBuffer(8, 3, 2, seed=3)
    add_steps(buffer, 0, 11)  # wrapped: slots hold steps 8, 9, 10, 3, ..., 7
    larger = ReplayBuffer(20, 3, 2)
    larger.load_state_dict(buffer.state_dict())
    assert (larger.pos, len(larger)) == (8, 8)
    assert larger.obs[:8, 0].tolist() == list(range(3, 11))
    add_steps(larger, 11, 1)
    assert larger.obs[8, 0].item() == 11
    smaller = ReplayBuffer(5, 3, 2)
    smaller.load_state_dict(buffer.state_dict())
    assert (smaller.pos, len(smaller)) == (0, 5) and smaller.obs[:, 0].tolist() == list(range(6, 11))
    partial = ReplayBuffer(8, 3, 2)
    add_steps(partial, 0, 4)
    grown = ReplayBuffer(10, 3, 2)
    grown.load_state_dict(partial.state_dict())
    assert (grown.pos, len(grown)) == (4, 4) and grown.rewards[:4].tolist() == [0.0, 1.0, 2.0, 3.0]


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda s: s.update(size=99), r"size=99"),
        (lambda s: s.update(obs=s["obs"][:3]), r"'obs' has shape \[3, 3\]; this buffer needs \[8, 3\]"),
        (lambda s: s.update(generator=torch.zeros(3, dtype=torch.uint8)), "unusable sampler state"),
    ],
)
def test_a_bad_state_fails_and_leaves_the_buffer_as_it_was(damage, message):
    source = ReplayBuffer(8, 3, 2, seed=3)
    add_steps(source, 100, 11)
    state = source.state_dict()
    damage(state)
    buffer = ReplayBuffer(8, 3, 2, seed=4)
    add_steps(buffer, 0, 5)
    before = [t.clone() for t in (buffer.obs, buffer.rewards)] + [buffer.generator.get_state()]
    with pytest.raises(ValueError, match=message):
        buffer.load_state_dict(state)
    assert (buffer.pos, len(buffer)) == (5, 5)
    assert all(torch.equal(a, b) for a, b in zip(before, [buffer.obs, buffer.rewards, buffer.generator.get_state()]))


def test_single_numpy_transitions_take_the_host_path_and_match_the_general_one():
    rng = np.random.default_rng(0)
    fast, general = ReplayBuffer(8, 4, 2, timeout_as_terminal=True), ReplayBuffer(8, 4, 2, timeout_as_terminal=True)
    for k in range(11):  # wraps around the ring
        obs, action = rng.random(4, dtype=np.float32), rng.random(2, dtype=np.float32)
        step = (obs, action, float(k), obs + 1, k % 5 == 0, k % 3 == 0)
        fast.add(*step)
        general.add(*(torch.as_tensor(v) if isinstance(v, np.ndarray) else v for v in step))
    assert (fast.pos, fast.size) == (general.pos, general.size) == (3, 8)
    for name in ("obs", "actions", "rewards", "next_obs", "dones"):
        torch.testing.assert_close(getattr(fast, name), getattr(general, name), rtol=0, atol=0)
    with pytest.raises(ValueError, match=r"actions has shape \[3\]"):
        fast.add(obs, np.zeros(3, np.float32), 0.0, obs, False, False)
    with pytest.raises(ValueError, match=r"next_obs has shape \[1\]; expected \[4\]"):
        fast.add(obs, action, 0.0, np.ones(1, np.float32), False, False)  # numpy would broadcast it
    with pytest.raises(ValueError, match=r"rewards has shape \[2\]"):
        fast.add(obs, action, np.zeros(2), obs, False, False)
    assert (fast.pos, fast.size) == (3, 8)
