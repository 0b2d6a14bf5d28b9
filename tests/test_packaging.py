"""A wheel carries assets/ (and conf/) inside the package, and the installed package finds them."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out), str(ROOT)],
        check=True, capture_output=True,
    )
    return next(out.glob("trifinger_mj-*.whl"))


def test_wheel_contains_data(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    for required in ("trifinger_mj/assets/scene.xml", "trifinger_mj/assets/trifinger_edu.xml",
                     "trifinger_mj/assets/spaces.yaml", "trifinger_mj/conf/config.yaml",
                     "trifinger_mj/conf/task/size.yaml", "trifinger_mj/conf/hydra/launcher/local.yaml",
                     "trifinger_mj/conf/experiment/paper/finetune.yaml", "trifinger_mj/agent/sac.py"):
        assert required in names, required


def test_installed_wheel_runs_outside_the_source_tree(wheel, tmp_path):
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(wheel)],
                   check=True, capture_output=True)
    script = (
        "import gymnasium as gym, trifinger_mj, trifinger_mj.paths as p;"
        "assert str(p.data_dir('assets')).startswith(%r), p.data_dir('assets');"
        "env = gym.make('TriFingerPushSize-v0'); env.reset(seed=0); env.step(env.action_space.sample());"
        "print('ok')" % str(target)
    )
    result = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True,
                            env={"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"})
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"
    # Hydra finds the packaged conf/ too.
    result = subprocess.run([sys.executable, "-m", "trifinger_mj.train", "task=size", "--cfg", "job"], cwd=tmp_path,
                            capture_output=True, text=True, env={"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"})
    assert result.returncode == 0, result.stderr
    assert "size_advanced" in result.stdout
