"""A wheel carries assets/ (and conf/) inside the package, and the installed package finds them; the study's
modules import each other without a circle."""

import ast
import subprocess
import sys
import zipfile
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

import pytest

pytestmark = pytest.mark.system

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
                     "trifinger_mj/conf/experiment/paper/finetune.yaml", "trifinger_mj/agent/sac.py",
                     "trifinger_mj/study/__main__.py"):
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


STUDY = "trifinger_mj.study"


def study_imports() -> dict[str, set[str]]:
    """Each module of trifinger_mj.study -> the modules of the package it imports, function bodies included.
    `from trifinger_mj.study import name` is the submodule `name` where there is one, else the package's
    __init__ (whose import runs before any of its modules')."""
    folder = ROOT / "trifinger_mj" / "study"
    modules = {path.stem for path in folder.glob("*.py")}

    def module_of(name: str) -> str | None:
        if name != STUDY and not name.startswith(STUDY + "."):
            return None
        head = name[len(STUDY) + 1:].split(".")[0]
        return head if head in modules else "__init__"

    graph = {}
    for path in folder.glob("*.py"):
        names = []
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names += [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level == 1:
                    base = f"{STUDY}.{base}" if base else STUDY
                names += [f"{base}.{alias.name}" for alias in node.names]
        graph[path.stem] = {m for m in map(module_of, names) if m is not None and m != path.stem}
    return graph


def test_study_modules_import_no_circle():
    graph = study_imports()
    assert {"plan", "definition"} <= graph["run"], graph  # the walk sees the package's imports
    try:
        list(TopologicalSorter(graph).static_order())
    except CycleError as err:
        pytest.fail(f"trifinger_mj.study imports in a circle: {' -> '.join(err.args[1])}")
