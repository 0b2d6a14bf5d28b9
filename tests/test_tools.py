"""The developer tools in tools/: they run on a git checkout of the repository."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.system

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.skipif(not (ROOT / ".git").exists(), reason="needs a git checkout")
def test_ab_agent_times_a_revision_against_the_checkout():
    result = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "ab_agent.py"), "HEAD", "--rounds", "2", "--seconds", "0.05",
         "--hidden", "8,8", "--batch", "8"],
        capture_output=True, text=True, timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert re.search(r"HEAD \d+\.\d updates/s, this checkout \d+\.\d, ratio \d\.\d{3}", result.stdout)


@pytest.mark.skipif(not (ROOT / ".git").exists(), reason="needs a git checkout")
def test_ab_agent_names_an_unknown_revision():
    result = subprocess.run([sys.executable, str(ROOT / "tools" / "ab_agent.py"), "no-such-rev"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode != 0 and "no-such-rev" in result.stderr


def test_device_check_runs_on_the_cpu(tmp_path):
    """The GPU check's code path on the CPU: the device-vs-CPU comparison and the timing table."""
    out = tmp_path / "report.md"
    result = subprocess.run([sys.executable, str(ROOT / "tools" / "device_check.py"), "--device", "cpu",
                             "--members", "1,2", "--seconds", "0.05", "--out", str(out)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    assert re.search(r"device update vs CPU update \(4 members, 5 updates\): max \|difference\| 0\.00e\+00", result.stdout)
    assert re.search(r"\| 2 \| \d+ \| \d+ \|", out.read_text())


def _fake_grasp_run(root: Path, seed: int, reward: str | None, success: float, task: str = "grasp") -> Path:
    import json

    import yaml
    run = root / f"reward={reward}" / f"seed={seed}"
    (run / "eval").mkdir(parents=True)
    split = {"return_mean": -40.0 - seed, "grasp_success_mean": success, "tips_on_block_mean": 3.0}
    (run / "eval" / "results.json").write_text(json.dumps({"meta": {"task": task, "episodes": 100},
                                                          "splits": {"in": split}}))
    (run / "config.yaml").write_text(yaml.safe_dump({"seed": seed, "task": {"env": {"reward": reward}}}))
    (run / "summary.json").write_text(json.dumps({"env_steps": 100_000}))
    return run


def test_grasp_summary_tests_each_group_of_seeds(tmp_path):
    # Known answers: seeds at 0.8-1.0 grasp at 2.5 %; seeds all at 0 leave nothing for a t test to judge.
    runs = [_fake_grasp_run(tmp_path, s, "still_100x", x) for s, x in enumerate([0.8, 0.9, 1.0])]
    runs += [_fake_grasp_run(tmp_path, s, None, 0.0) for s in range(3)]
    out = tmp_path / "summary.csv"
    result = subprocess.run([sys.executable, str(ROOT / "tools" / "grasp_summary.py"), *map(str, runs),
                             "--out", str(out), "--alpha", "0.025"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert re.search(r"still_100x reward, 100,000 env steps, 3 seeds: grasp success 0.80, 0.90, 1.00; mean 0.900 "
                     r"\[\+0.\d+, \+1.\d+\], p = 0.00\d+ \(one-sample t, 97.5% interval\): grasps", result.stdout)
    assert "paper reward, 100,000 env steps, 3 seeds: grasp success 0.00, 0.00, 0.00" in result.stdout
    assert "no spread to test (3 seeds, all 0.00)" in result.stdout
    lines = out.read_text().splitlines()
    assert lines[0].startswith("seed,env_steps,reward,episodes,grasp_success_mean") and len(lines) == 7
    assert lines[1].startswith("0,100000,paper,100,0.0,3.0,") and ",-40.0," in lines[1]


def test_grasp_summary_names_a_run_it_cannot_read(tmp_path):
    push = _fake_grasp_run(tmp_path, 0, None, 0.0, task="push")
    result = subprocess.run([sys.executable, str(ROOT / "tools" / "grasp_summary.py"), str(push), "--out",
                             str(tmp_path / "s.csv")], capture_output=True, text=True, timeout=60)
    assert result.returncode != 0 and "not an in-distribution evaluation of a grasp run (task 'push'" in result.stderr
    result = subprocess.run([sys.executable, str(ROOT / "tools" / "grasp_summary.py"), str(tmp_path), "--out",
                             str(tmp_path / "s.csv")], capture_output=True, text=True, timeout=60)
    assert result.returncode != 0 and "no eval/results.json; run `python -m trifinger_mj.evaluate" in result.stderr
    assert not (tmp_path / "s.csv").exists()  # nothing written when a run cannot be read
