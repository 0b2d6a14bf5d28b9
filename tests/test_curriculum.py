"""Curriculum schedules: fixed switch points, the adaptive rule, validation and state round trips."""

import pytest

from trifinger_mj.curriculum import Curriculum, CurriculumConfig

pytestmark = pytest.mark.unit


def test_fixed_schedule_switches_at_the_first_episode_end_after_each_point():
    curriculum = Curriculum(CurriculumConfig("three", ("preliminary", "intermediate", "advanced"), (1000, 2000)), 3000)
    assert curriculum.stage_name == "preliminary"
    assert not curriculum.on_episode_end(750, False)
    assert curriculum.on_episode_end(1000, False) and curriculum.stage_name == "intermediate"
    assert not curriculum.on_episode_end(1250, True)
    assert curriculum.on_episode_end(2250, True) and curriculum.stage_name == "advanced"
    assert not curriculum.on_episode_end(2500, True)
    assert curriculum.switches == [1000, 2250]


def test_unset_switch_points_split_the_budget_evenly():
    assert CurriculumConfig("two", ("preliminary", "advanced")).switch_points(10_000) == (5000,)
    assert CurriculumConfig("three", ("preliminary", "intermediate", "advanced")).switch_points(9000) == (3000, 6000)
    assert CurriculumConfig().switch_points(100) == ()


@pytest.mark.parametrize(
    "switch_at, message",
    [
        ((2000, 1000), "must be positive and strictly increasing"),
        ((1000, 1000), "must be positive and strictly increasing"),
        ((0, 1000), "must be positive and strictly increasing"),
        ((1000, 5000), r"reaches past the budget: the last switch must come before total_steps=3000"),
        ((1000,), r"has 1 value\(s\); 3 stages .* need 2"),
    ],
)
def test_bad_switch_points(switch_at, message):
    config = CurriculumConfig("three", ("preliminary", "intermediate", "advanced"), switch_at)
    with pytest.raises(ValueError, match=message):
        config.switch_points(3000)


def test_bad_curriculum_values():
    with pytest.raises(ValueError, match=r"unknown \['expert'\]"):
        CurriculumConfig(stages=("preliminary", "expert"))
    with pytest.raises(ValueError, match="threshold"):
        CurriculumConfig(adaptive=True, threshold=1.5)
    with pytest.raises(ValueError, match="window"):
        CurriculumConfig(adaptive=True, window=0)
    with pytest.raises(ValueError, match=r"switch_at=\[100\] is not used by an adaptive curriculum"):
        CurriculumConfig(stages=("preliminary", "advanced"), switch_at=(100,), adaptive=True)


def test_adaptive_advances_on_rolling_success_rate():
    config = CurriculumConfig("adaptive", ("preliminary", "advanced"), adaptive=True, threshold=0.75, window=4)
    curriculum = Curriculum(config, 10_000)
    for step, success in [(250, True), (500, True), (750, False)]:
        assert not curriculum.on_episode_end(step, success)  # window not full yet
    assert not curriculum.on_episode_end(1000, False)  # 2 of 4
    assert not curriculum.on_episode_end(1250, True)  # 2 of 4
    assert not curriculum.on_episode_end(1500, True)  # 2 of 4
    assert curriculum.on_episode_end(1750, True)  # 3 of 4 = 0.75
    assert curriculum.stage_name == "advanced" and curriculum.switches == [1750]


def test_adaptive_falls_back_on_a_step_limit():
    config = CurriculumConfig("adaptive", ("preliminary", "advanced"), adaptive=True, window=4, max_stage_steps=1000)
    curriculum = Curriculum(config, 10_000)
    assert not curriculum.on_episode_end(750, False)
    assert curriculum.on_episode_end(1000, False)


def test_state_round_trip():
    config = CurriculumConfig("adaptive", ("preliminary", "intermediate", "advanced"), adaptive=True, window=3)
    a = Curriculum(config, 10_000)
    for step, success in [(100, True), (200, True), (300, True), (400, True)]:
        a.on_episode_end(step, success)
    b = Curriculum(config, 10_000)
    b.load_state_dict(a.state_dict())
    assert b.state_dict() == a.state_dict()
    assert a.on_episode_end(600, True) == b.on_episode_end(600, True)
