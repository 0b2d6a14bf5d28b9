"""The population bench's update timing: what it times (the speed itself is measured by
`python -m trifinger_mj.bench population`, not asserted here)."""

import dataclasses

import pytest

from trifinger_mj.agent import SAC, from_preset
from trifinger_mj.agent.population import Population
from trifinger_mj.bench import population as bench
from trifinger_mj.bench.train import compose

pytestmark = pytest.mark.unit


@pytest.mark.parametrize("members, learner", [(0, SAC), (3, Population)])
def test_update_seconds_times_the_updates_of_one_agent_or_of_a_population(monkeypatch, members, learner):
    config = from_preset("cpu_fast", device="cpu", hidden_sizes=(8, 8), batch_size=4)
    calls = []
    original = learner.update

    def update(self, batch):
        calls.append(batch.obs.shape)
        return original(self, batch)

    monkeypatch.setattr(learner, "update", update)
    seconds = bench.update_seconds(config, members, updates=7)
    assert seconds > 0 and len(calls) == 7 + 5  # 5 untimed first
    assert set(calls) == {(4, bench.OBS_DIM) if members == 0 else (members, 4, bench.OBS_DIM)}


def test_updates_in_a_run_start_at_learning_starts_at_the_configs_rate():
    config = compose(["+experiment=quickstart", "agent=cpu_fast"])
    config = dataclasses.replace(config, total_steps=2000,
                                 agent=dataclasses.replace(config.agent, learning_starts=256))
    assert bench.updates_in(config) == (2000 - 256) * config.agent.updates_per_step == 872


def test_the_fit_recovers_a_known_shared_and_own_cost():
    # per-member cost 0.6 / K + 1.5 (ms) at K = 1, 2, 4, 8: the fit gives both parts back
    shared, own = bench.shared_and_own({k: 0.6 / k + 1.5 for k in (1, 2, 4, 8)})
    assert shared == pytest.approx(0.6) and own == pytest.approx(1.5)
    with pytest.raises(ValueError, match="two or more population sizes"):
        bench.shared_and_own({4: 1.7})
