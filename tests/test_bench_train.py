"""The training profile: each part's time counted once, and the parts of a tiny real run."""

import pytest

from trifinger_mj.bench import train as bench
from trifinger_mj.env import TriFingerEnv

from helpers import tiny_config

pytestmark = pytest.mark.integration



def test_part_timer_counts_nested_time_once(monkeypatch):
    clock = [0.0]
    monkeypatch.setattr(bench.time, "perf_counter", lambda: clock[0])
    timer = bench.PartTimer()

    def inner():
        clock[0] += 2.0

    timed_inner = timer.wrap(inner, "inner")

    def outer():
        clock[0] += 1.0
        timed_inner()

    timer.wrap(outer, "outer")()
    assert timer.seconds == {"inner": 2.0, "outer": 1.0}  # exclusive times
    timer.wrap(outer, "evaluation")()  # inclusive: its nested call is its own
    assert timer.seconds["evaluation"] == 3.0 and timer.calls["inner"] == 1


def test_profile_of_a_tiny_run_covers_the_parts_and_restores_them():
    step = TriFingerEnv.step
    wall, timer = bench.profile(tiny_config())
    assert TriFingerEnv.step is step  # unpatched afterwards
    assert timer.calls["env step"] == 300 and timer.calls["SAC update"] == 251
    assert timer.calls["evaluation"] == 1 and timer.calls["checkpoints"] >= 2
    assert 0 < sum(timer.seconds.values()) <= wall


def test_main_scales_evaluation_work_to_the_shorter_run(monkeypatch, capsys):
    seen = []
    monkeypatch.setattr(bench, "profile", lambda config: (seen.append(config), (1.0, bench.PartTimer()))[1])
    assert bench.main(["--steps", "8000", "+experiment=quickstart"]) == 0  # 40 evaluations of 30 in 800 k
    assert seen[0].eval.episodes == 12 and seen[0].eval.every == 0 and seen[0].total_steps == 8000
    assert bench.main(["--steps", "8000", "+experiment=quickstart", "eval.every=0"]) == 0  # one at the end
    assert seen[1].eval.episodes == 1


def test_compose_applies_overrides_and_rejects_short_runs(capsys):
    config = bench.compose(["+experiment=quickstart", "seed=3"])
    assert config.seed == 3 and config.task.stages["advanced"] == "paper_fixed_jitter"
    with pytest.raises(SystemExit):
        bench.main(["--steps", "100"])
    assert "--steps must be at least 2000" in capsys.readouterr().err
