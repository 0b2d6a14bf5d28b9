"""Checkpoints in named parts: round trips, partial loads, and errors that leave the agent untouched."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

from trifinger_mj.agent import POLICY_ONLY, RESUME, SAC, WHOLE_MODEL, ReplayBuffer, SACConfig, load, save

pytestmark = pytest.mark.unit

CONFIG = SACConfig(device="cpu", hidden_sizes=(32, 32), batch_size=16, buffer_size=1000)
OBS = np.random.default_rng(1).standard_normal((20, 56)).astype(np.float32)


def trained_agent(obs_dim: int = 56, seed: int = 0, updates: int = 3) -> tuple[SAC, ReplayBuffer]:
    torch.manual_seed(seed)
    agent = SAC(obs_dim, 9, CONFIG)
    rng = np.random.default_rng(seed)
    buffer = ReplayBuffer(100, obs_dim, 9, seed=seed)
    buffer.add(rng.standard_normal((100, obs_dim)), rng.uniform(-1, 1, (100, 9)), rng.standard_normal(100),
               rng.standard_normal((100, obs_dim)), np.zeros(100, bool), np.zeros(100, bool))
    for _ in range(updates):
        agent.update(buffer.sample(16))
    return agent, buffer


def snapshot(agent: SAC) -> dict[str, torch.Tensor]:
    tensors = {"log_alpha": agent.log_alpha.detach().clone()}
    for part in ("actor", "critic", "critic_target"):
        for name, value in getattr(agent, part).state_dict().items():
            tensors[f"{part}.{name}"] = value.clone()
    return tensors


def assert_same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor], prefix: str = "") -> None:
    for name in a:
        if name.startswith(prefix):
            assert torch.equal(a[name], b[name]), name


def test_file_loads_with_weights_only(tmp_path):
    agent, _ = trained_agent()
    save(tmp_path / "ckpt.pt", agent, counters={"env_steps": 1234}, extra={"run": "a", "seeds": [1, 2]})
    data = torch.load(tmp_path / "ckpt.pt", weights_only=True)
    assert set(data["parts"]) == set(RESUME)
    assert data["meta"]["obs_dim"] == 56 and data["meta"]["hidden_sizes"] == [32, 32]
    assert data["parts"]["counters"] == {"updates": 3, "env_steps": 1234}
    assert list(tmp_path.iterdir()) == [tmp_path / "ckpt.pt"]  # no temporary file left behind


def test_round_trip_reproduces_actions_bit_for_bit(tmp_path):
    agent, _ = trained_agent()
    save(tmp_path / "ckpt.pt", agent)
    fresh = SAC(56, 9, CONFIG)
    load(tmp_path / "ckpt.pt", fresh, WHOLE_MODEL)
    np.testing.assert_array_equal(fresh.act(OBS, deterministic=True), agent.act(OBS, deterministic=True))
    torch.manual_seed(5)
    stochastic = agent.act(OBS)
    torch.manual_seed(5)
    np.testing.assert_array_equal(fresh.act(OBS), stochastic)
    assert_same(snapshot(agent), snapshot(fresh))


def test_resume_continues_training_exactly(tmp_path):
    agent, buffer = trained_agent()
    save(tmp_path / "ckpt.pt", agent)
    torch.save(buffer.state_dict(), tmp_path / "replay.pt")
    agent.update(buffer.sample(16))  # the run goes on ...

    resumed = SAC(56, 9, CONFIG)  # ... and a requeued copy starts again from the files
    info = load(tmp_path / "ckpt.pt", resumed, RESUME)
    resumed_buffer = ReplayBuffer(100, 56, 9)
    resumed_buffer.load_state_dict(torch.load(tmp_path / "replay.pt", weights_only=True))
    resumed.update(resumed_buffer.sample(16))
    assert info.counters["updates"] == 3 and resumed.num_updates == 4
    assert_same(snapshot(agent), snapshot(resumed))


def test_policy_only_loads_the_actor_and_keeps_a_fresh_critic(tmp_path):
    agent, _ = trained_agent()
    save(tmp_path / "ckpt.pt", agent)
    torch.manual_seed(1)
    fresh = SAC(56, 9, CONFIG)
    before = snapshot(fresh)
    info = load(tmp_path / "ckpt.pt", fresh, POLICY_ONLY)
    after = snapshot(fresh)
    assert info.parts == ("actor",)
    assert_same(after, snapshot(agent), "actor.")
    assert_same(after, before, "critic")
    assert_same(after, before, "log_alpha")
    assert not fresh.critic_optimizer.state and fresh.num_updates == 0


def test_critic_without_its_target_resets_the_target_to_it(tmp_path):
    agent, _ = trained_agent()
    save(tmp_path / "ckpt.pt", agent)
    fresh = SAC(56, 9, CONFIG)
    load(tmp_path / "ckpt.pt", fresh, ("critic",))
    for online, target in zip(fresh.critic.parameters(), fresh.critic_target.parameters()):
        assert torch.equal(online, target)


def test_optimizer_parts_keep_the_agents_own_learning_rate(tmp_path):
    agent, _ = trained_agent()
    save(tmp_path / "ckpt.pt", agent)
    fresh = SAC(56, 9, SACConfig(device="cpu", hidden_sizes=(32, 32), batch_size=16, buffer_size=1000, lr=1e-5))
    load(tmp_path / "ckpt.pt", fresh, ("critic_optimizer",))
    assert fresh.critic_optimizer.param_groups[0]["lr"] == 1e-5
    saved_state = agent.critic_optimizer.state_dict()["state"][0]["exp_avg"]
    assert torch.equal(fresh.critic_optimizer.state_dict()["state"][0]["exp_avg"], saved_state)


def test_shape_mismatch_names_the_part_and_both_shapes(tmp_path):
    source, _ = trained_agent(obs_dim=56)
    save(tmp_path / "ckpt.pt", source)
    target, _ = trained_agent(obs_dim=58)  # mass and friction appended to the observation
    before = snapshot(target)
    with pytest.raises(ValueError) as error:
        load(tmp_path / "ckpt.pt", target, POLICY_ONLY)
    message = str(error.value)
    assert "'actor'" in message and "net.0.weight" in message
    assert "[32, 56] in the file but [32, 58] in the agent" in message
    assert "obs_dim=56" in message and "obs_dim=58" in message
    assert_same(snapshot(target), before)


def test_a_bad_later_part_leaves_earlier_parts_untouched(tmp_path):
    agent, _ = trained_agent()
    save(tmp_path / "ckpt.pt", agent)
    data = torch.load(tmp_path / "ckpt.pt", weights_only=True)
    data["parts"]["critic"]["out_bias"] = torch.zeros(3, 1)
    torch.save(data, tmp_path / "broken.pt")
    fresh = SAC(56, 9, CONFIG)
    before = snapshot(fresh)
    with pytest.raises(ValueError, match=r"'critic'.*out_bias has shape \[3, 1\] in the file but \[2, 1\]"):
        load(tmp_path / "broken.pt", fresh, ("actor", "critic"))
    assert_same(snapshot(fresh), before)


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda d: d["parts"]["rng"].update(torch=torch.zeros(3, dtype=torch.uint8)), r"part 'rng' is malformed"),
        (lambda d: d["parts"]["counters"].pop("updates"), r"part 'counters' is malformed \(KeyError"),
        (lambda d: d["parts"]["counters"].update(updates=-1), r"holds updates=-1, not a count"),
        (lambda d: d["parts"]["critic_optimizer"]["state"][0].update(exp_avg=[0.0]), r"exp_avg of parameter 0 is a list"),
        (lambda d: d["parts"]["actor"].update({"net.0.bias": 0.5}), r"net.0.bias is a float, not a tensor"),
        (lambda d: d.pop("meta"), r"damaged trifinger_mj.sac checkpoint: its 'meta' entry"),
    ],
)
def test_a_malformed_part_fails_before_anything_is_copied(tmp_path, damage, message):
    source, _ = trained_agent(seed=1)
    save(tmp_path / "ckpt.pt", source)
    data = torch.load(tmp_path / "ckpt.pt", weights_only=True)
    damage(data)
    torch.save(data, tmp_path / "broken.pt")
    agent, _ = trained_agent(seed=2, updates=2)
    before, updates = snapshot(agent), agent.num_updates
    adam_before = copy.deepcopy(agent.critic_optimizer.state_dict())
    rng_before = torch.get_rng_state()
    with pytest.raises(ValueError, match=message):
        load(tmp_path / "broken.pt", agent, RESUME)
    assert_same(snapshot(agent), before)
    assert agent.num_updates == updates and torch.equal(torch.get_rng_state(), rng_before)
    state = agent.critic_optimizer.state_dict()["state"]
    assert all(torch.equal(state[i]["exp_avg"], adam_before["state"][i]["exp_avg"]) for i in state)


def test_unknown_missing_and_unreadable(tmp_path):
    agent, _ = trained_agent()
    save(tmp_path / "ckpt.pt", agent)
    with pytest.raises(ValueError, match=r"unknown checkpoint part\(s\) \['policy'\]; the parts are \['actor'"):
        load(tmp_path / "ckpt.pt", agent, ("policy",))
    data = torch.load(tmp_path / "ckpt.pt", weights_only=True)
    del data["parts"]["rng"]
    torch.save(data, tmp_path / "no_rng.pt")
    with pytest.raises(ValueError, match=r"has no part\(s\) \['rng'\]"):
        load(tmp_path / "no_rng.pt", agent, RESUME)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable checkpoint"):
        load(tmp_path / "junk.pt", agent)
    torch.save({"state_dict": {}}, tmp_path / "foreign.pt")
    with pytest.raises(ValueError, match="not a trifinger_mj.sac checkpoint"):
        load(tmp_path / "foreign.pt", agent)


def test_extra_must_be_plain_data(tmp_path):
    agent, _ = trained_agent(updates=0)
    with pytest.raises(TypeError, match=r"extra\['config'\] holds a numpy.float64"):
        save(tmp_path / "ckpt.pt", agent, extra={"config": np.float64(0.5)})
    assert not list(tmp_path.iterdir())


def test_save_parts_keeps_what_a_transfer_loads_and_nothing_a_resume_needs(tmp_path):
    from trifinger_mj.agent.checkpoint import read_extra, save_parts

    agent, _ = trained_agent()
    save(tmp_path / "full.pt", agent, counters={"env_steps": 99}, extra={"run": "a"})
    save_parts(tmp_path / "full.pt", tmp_path / "transfer.pt")
    assert (tmp_path / "transfer.pt").stat().st_size < 0.7 * (tmp_path / "full.pt").stat().st_size
    assert read_extra(tmp_path / "transfer.pt") == {"run": "a"}
    fresh = SAC(56, 9, CONFIG)
    loaded = load(tmp_path / "transfer.pt", fresh, WHOLE_MODEL)
    assert loaded.counters == {"updates": 3, "env_steps": 99}
    assert_same(snapshot(fresh), snapshot(agent))
    before = snapshot(fresh)
    with pytest.raises(ValueError, match="has no part"):  # a resume needs the optimizers: refused, untouched
        load(tmp_path / "transfer.pt", fresh, RESUME)
    assert_same(snapshot(fresh), before)
    with pytest.raises(ValueError, match="has no part"):  # and a stripped file cannot be stripped further up
        save_parts(tmp_path / "transfer.pt", tmp_path / "again.pt", RESUME)
    assert not (tmp_path / "again.pt").exists()
