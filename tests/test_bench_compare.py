"""bench compare: two groups of exported runs on the study's endpoints, with the t tests it names."""

import json

import numpy as np
import pytest

from trifinger_mj import stats
from trifinger_mj.bench import compare

pytestmark = pytest.mark.unit


def _export(folder, seed, late, jump, final, budget=1000):
    """A run as the study exports it: a binned curve at 0.1 until 70 % of the budget, then `late`."""
    run = folder / f"seed={seed}"
    (run / "eval").mkdir(parents=True)
    steps = np.arange(100, budget + 1, 100)
    rows = ["env_step,episodes,stage,wall_time,fractional_success"]
    rows += [f"{s},1,0,{s / 100},{late if s > 0.7 * budget else 0.1}" for s in steps]
    (run / "curve.csv").write_text("\n".join(rows) + "\n")
    (run / "summary.json").write_text(json.dumps({"env_steps": budget, "transfer": {
        "zero_shot": {"fractional_success_mean": jump}}}))
    (run / "eval" / "results.json").write_text(json.dumps({"splits": {
        "in": {"fractional_success_mean": final}, "ood": {"fractional_success_mean": final / 2}}}))


def test_compare_tests_the_late_levels_paired_by_seed_and_each_groups_gain_over_its_jump(tmp_path):
    a_late, b_late = [0.5, 0.6, 0.55], [0.3, 0.45, 0.35]
    for seed in range(3):
        _export(tmp_path / "a", seed, a_late[seed], 0.3, 0.6)
        _export(tmp_path / "b", seed, b_late[seed], 0.3, 0.4)
    table = compare.compare(tmp_path / "a", tmp_path / "b", paired=True)
    expected = stats.paired(a_late, b_late)
    row = next(line for line in table.splitlines() if line.startswith("| late:"))
    assert f"{expected.effect:+.3f} [{expected.low:+.3f}, {expected.high:+.3f}], p = {expected.p:.3f}" in row
    assert "0.550 (0.50 / 0.60 / 0.55)" in row
    assert "+0.000 (the same in every seed)" in next(line for line in table.splitlines() if line.startswith("| jump"))
    gain = stats.paired(a_late, [0.3] * 3)
    assert f"| A | {gain.effect:+.3f} [{gain.low:+.3f}" in table
    welch = stats.welch(a_late, b_late)
    assert f"{welch.effect:+.3f} [{welch.low:+.3f}, {welch.high:+.3f}]" in compare.compare(tmp_path / "a", tmp_path / "b",
                                                                                          paired=False)


def test_compare_refuses_a_folder_without_runs(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    _export(tmp_path / "b", 0, 0.5, 0.3, 0.5)
    assert compare.main([str(tmp_path / "empty"), str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert "holds no runs" in err and len(err.strip().splitlines()) == 1  # one line, not the usage text
