"""The developer tools in tools/: they run on a git checkout of the repository."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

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
