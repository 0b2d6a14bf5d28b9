"""The fault matrix: every entry point (train, evaluate, analyze, study, bench) fed a damaged file of each kind
it reads (checkpoint, replay buffer, CSV log, summary, study file), or pointed at a folder it cannot write or
one another process holds, fails with a non-zero exit and one line on stderr that names the file or folder,
and leaves every byte of the folders it was pointed at as it found them."""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Callable, Iterator

import pytest

from trifinger_mj import analyze, evaluate
from trifinger_mj.bench import __main__ as bench
from trifinger_mj.study import claims
from trifinger_mj.study import cli as study_cli

from helpers import TINY, hold_lock, run_cli, tree

pytestmark = pytest.mark.system


DAMAGES: dict[str, Callable[[bytes], bytes]] = {
    "cut short": lambda data: data[: max(1, len(data) // 3)],
    "foreign bytes": lambda data: bytes((i * 131 + 7) % 256 for i in range(len(data))),  # not UTF-8, no zip
    "empty": lambda data: b"",
}


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    """A finished tiny run (runs/<condition>/seed=0) with its evaluation, to be copied by each case."""
    root = tmp_path_factory.mktemp("faults")
    run_cli([*TINY, f"out_dir={root / 'runs'}", "quiet=true"], root)
    run_dir = next((root / "runs").rglob("summary.json")).parent
    subprocess.run([sys.executable, "-m", "trifinger_mj.evaluate", str(run_dir), "--episodes", "1", "--splits", "in"],
                   cwd=root, check=True, capture_output=True, timeout=300)
    return root


@pytest.fixture
def workspace(finished_run, tmp_path) -> tuple[Path, Path]:
    """A copy of the finished run's folder tree; returns (root, run folder)."""
    root = tmp_path / "w"
    shutil.copytree(finished_run, root, symlinks=True)
    return root, next((root / "runs").rglob("summary.json")).parent


IN_PROCESS = {  # entry points without Hydra run in this process (no start-up cost); train runs as a process
    "trifinger_mj.evaluate": evaluate.main, "trifinger_mj.analyze": analyze.main,
    "trifinger_mj.study": study_cli.main, "trifinger_mj.bench": lambda argv: bench.main(argv),
}


@contextlib.contextmanager
def working_dir(path: Path) -> Iterator[None]:
    previous = Path.cwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(previous)


def run_module(module: str, args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """`python -m module args` in `cwd`: its exit code, stdout and stderr."""
    if module not in IN_PROCESS:
        return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, capture_output=True, text=True,
                              timeout=300)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), working_dir(cwd):
        try:
            code = IN_PROCESS[module](args)
        except SystemExit as exit_:  # argparse's errors, and sys.exit in a command
            code = exit_.code if isinstance(exit_.code, int) else 1
            if not isinstance(exit_.code, int) and exit_.code is not None:
                print(exit_.code, file=sys.stderr)
    return subprocess.CompletedProcess([module, *args], code, out.getvalue(), err.getvalue())


def assert_refused(result: subprocess.CompletedProcess, names: str, root: Path, before: dict) -> None:
    """A non-zero exit, one line on stderr naming `names` (no traceback, no usage text), nothing changed."""
    lines = result.stderr.strip().splitlines()
    assert result.returncode != 0 and len(lines) == 1 and "Traceback" not in result.stderr, result.stderr[-3000:]
    assert names in lines[0], lines[0]
    assert tree(root) == before


def commands(root: Path, run_dir: Path) -> dict[str, tuple[str, list[str]]]:
    """What each entry point is asked to do with the run (or its condition folder)."""
    runs = f"out_dir={root / 'runs'}"
    return {
        "train (extend)": ("trifinger_mj.train", [*TINY, "total_steps=300", runs]),
        "train (rerun)": ("trifinger_mj.train", [*TINY, runs]),
        "evaluate": ("trifinger_mj.evaluate", [str(run_dir), "--episodes", "1", "--splits", "in"]),
        "analyze": ("trifinger_mj.analyze", [str(run_dir)]),
        "bench compare": ("trifinger_mj.bench", ["compare", str(run_dir.parent), str(run_dir.parent)]),
    }


# Which file each entry point reads, relative to the run folder.
READS = [
    ("train (extend)", "checkpoints/latest.pt"),
    ("train (extend)", "checkpoints/replay.pt"),
    ("train (extend)", "episodes.csv"),
    ("train (extend)", "evaluations.csv"),
    ("train (extend)", "summary.json"),
    ("train (rerun)", "checkpoints/final.pt"),
    ("train (rerun)", "summary.json"),
    ("evaluate", "checkpoints/final.pt"),
    ("analyze", "episodes.csv"),
    ("analyze", "summary.json"),
    ("analyze", "eval/results.json"),
    ("bench compare", "evaluations.csv"),
    ("bench compare", "summary.json"),
]
# A log cut short is what a crash mid-write leaves (its last row is dropped), an empty one a run killed before
# its first row: both are read as such, not refused.
LOGS = {"episodes.csv", "evaluations.csv"}


@pytest.mark.parametrize("damage", DAMAGES)
@pytest.mark.parametrize("entry, file", READS, ids=[f"{e}: {f}" for e, f in READS])
def test_a_damaged_file_is_one_line_and_changes_nothing(workspace, entry, file, damage):
    root, run_dir = workspace
    if damage != "foreign bytes" and Path(file).name in LOGS:
        pytest.skip(f"a log {damage} is read as a crash leaves it")
    path = run_dir / file
    path.write_bytes(DAMAGES[damage](path.read_bytes()))
    before = tree(root)
    module, args = commands(root, run_dir)[entry]
    assert_refused(run_module(module, args, root), file.split("/")[-1], root, before)


# What study --report-only reads of each exported run, relative to results/<task>/<condition>/seed=K.
EXPORTS = ["curve.csv", "evaluations.csv", "summary.json", "eval/results.json"]


@pytest.mark.parametrize("damage", ["cut short", "foreign bytes"])
@pytest.mark.parametrize("file", EXPORTS)
def test_a_damaged_export_is_one_line_and_the_report_is_not_written(tiny_study, tmp_path, file, damage):
    results = tmp_path / "results"
    shutil.copytree(tiny_study[0] / "results", results)
    path = results / "goal" / "scratch" / "seed=0" / file
    if damage == "cut short" and path.suffix == ".csv":
        path.write_bytes(path.read_bytes().splitlines(keepends=True)[0][:5])  # within the header
    else:
        path.write_bytes(DAMAGES[damage](path.read_bytes()))
    before = tree(tmp_path)
    result = run_module("trifinger_mj.study", ["tiny", "--report-only", f"--results={results}",
                                               f"--docs={tmp_path / 'docs'}"], tmp_path)
    assert_refused(result, f"cannot build the report from {results}: {path}", tmp_path, before)
    assert result.returncode == 2


@pytest.mark.parametrize("damage", ["a duplicate key", "cut short", "foreign bytes"])
def test_a_damaged_claims_file_is_one_line_and_the_report_is_not_written(tiny_study, tmp_path, monkeypatch, damage):
    claims_file = tmp_path / "claims.yaml"
    text = claims.PAPER_CLAIMS.read_bytes()
    claims_file.write_bytes({"a duplicate key": text.replace(b"    kind: better\n", b"    kind: better\n    kind: matches\n", 1),
                             "cut short": text[: len(text) // 3], "foreign bytes": DAMAGES["foreign bytes"](text)}[damage])
    monkeypatch.setattr(claims, "PAPER_CLAIMS", claims_file)
    claims.paper_claims.cache_clear()
    results = tmp_path / "results"
    shutil.copytree(tiny_study[0] / "results", results)
    before = tree(tmp_path)
    try:
        result = run_module("trifinger_mj.study", ["tiny", "--report-only", f"--results={results}",
                                                   f"--docs={tmp_path / 'docs'}"], tmp_path)
    finally:
        claims.paper_claims.cache_clear()
    assert_refused(result, f"cannot build the report from {results}: {claims_file}", tmp_path, before)


def test_extending_past_a_damaged_replay_buffer_keeps_the_finished_run(workspace):
    """The training layer's own guard, where the launch check is bypassed: the finished run's summary and
    final checkpoint stay until everything its resume reads has been read."""
    root, run_dir = workspace
    replay = run_dir / "checkpoints" / "replay.pt"
    replay.write_bytes(replay.read_bytes()[:2000])
    result = run_module("trifinger_mj.train", ["~hydra.callbacks.check_config", *TINY, "total_steps=300",
                                               f"out_dir={root / 'runs'}"], root)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and "replay.pt is not a readable replay buffer" in lines[0]
    assert "delete it to resume with an empty buffer" in lines[0]
    assert (run_dir / "summary.json").exists() and (run_dir / "checkpoints" / "final.pt").exists()
    # and the same with the original budget: still finished, nothing to do
    assert run_module("trifinger_mj.train", [*TINY, f"out_dir={root / 'runs'}"], root).returncode == 0


@pytest.fixture
def immutable(tmp_path) -> Path:
    """A folder nothing can be created in, even by root (chattr +i); skipped where that is not available."""
    folder = tmp_path / "immutable"
    folder.mkdir()
    if shutil.which("chattr") is None or subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode:
        pytest.skip("chattr +i is not available here")
    yield folder
    subprocess.run(["chattr", "-i", str(folder)], check=True)


@pytest.fixture(params=["immutable", "under a file"])
def unwritable(request, tmp_path) -> Path:
    """A folder path that cannot be created: inside an immutable folder, or under a regular file."""
    if request.param == "under a file":
        (tmp_path / "a_file").write_text("")
        return tmp_path / "a_file" / "out"
    return request.getfixturevalue("immutable") / "out"


def test_an_output_folder_that_cannot_be_created_is_one_line(workspace, unwritable):
    root, run_dir = workspace
    before = tree(root)
    cases = [
        ("trifinger_mj.train", [*TINY, f"out_dir={unwritable}"], f"out_dir {unwritable} cannot be created"),
        ("trifinger_mj.train", [*TINY, f"hydra.run.dir={unwritable}"], f"hydra.run.dir {unwritable} cannot be"),
        ("trifinger_mj.train", ["-m", *TINY, f"out_dir={unwritable}", "seed=0,1"], f"out_dir {unwritable} cannot"),
        ("trifinger_mj.evaluate", [str(run_dir), "--episodes", "1", "--splits", "in", "--out", str(unwritable)],
         f"--out {unwritable} cannot be created"),
        ("trifinger_mj.analyze", [str(run_dir), "--out", str(unwritable)], f"--out {unwritable} cannot be created"),
        ("trifinger_mj.bench", ["compare", str(run_dir.parent), str(run_dir.parent), "--out", str(unwritable / "t.md")],
         f"{unwritable} cannot be created"),
        ("trifinger_mj.study", ["tiny", "--runs", str(unwritable), "--results", str(root / "r"), "--docs",
                                str(root / "d")], f"cannot write {unwritable}"),
    ]
    for module, args, message in cases:
        result = run_module(module, args, root)
        assert_refused(result, message, root, before)
        assert "cannot" in result.stderr


def test_a_busy_run_folder_is_one_line_and_changes_nothing(workspace):
    root, run_dir = workspace
    holder = hold_lock(run_dir)
    try:
        before = tree(root)
        result = run_module("trifinger_mj.train", [*TINY, "total_steps=300", f"out_dir={root / 'runs'}"], root)
        assert_refused(result, "is in use by pid", root, before)
        assert result.returncode == 1  # still running: try again later
    finally:
        holder.kill()
        holder.wait()


@pytest.mark.parametrize("held", ["runs", "results", "docs"])
def test_a_second_study_on_the_same_runs_results_or_report_is_refused(tmp_path, held):
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        folders = {"runs": tmp_path / "runs", "results": tmp_path / "results", "docs": tmp_path / "docs"}
        lock = folders[held] / (".study_tiny.study.lock" if held == "docs" else ".study.lock")
        lock.parent.mkdir(parents=True)
        lock.write_text(str(sleeper.pid))  # as a live study process holds it
        before = tree(tmp_path)
        args = ["tiny", *(f"--{name}={folder}" for name, folder in folders.items())]
        doing = {"runs": "working on", "results": "exporting to", "docs": "writing"}[held]
        result = run_module("trifinger_mj.study", args, tmp_path)
        assert_refused(result, f"another study process (pid {sleeper.pid}) is {doing}", tmp_path, before)
        assert result.returncode == 2
        if held != "runs":  # a report rebuilt from results being exported, or into a report being written: no
            result = run_module("trifinger_mj.study", [*args, "--report-only"], tmp_path)
            assert_refused(result, f"another study process (pid {sleeper.pid}) is {doing}", tmp_path, before)
    finally:
        sleeper.kill()
        sleeper.wait()


STUDY_FILE_FAULTS = {
    "duplicate condition": ("conditions:\n  scratch: {}\n  scratch: {}\n", "line 3: duplicate key 'scratch' (first on line 2)"),
    "duplicate seeds": ("name: x\nseeds: [0]\nseeds: [1]\n", "line 3: duplicate key 'seeds' (first on line 2)"),
    "bad syntax": ("name: x\nseeds: [0, 1\n", "x.yaml: line 3"),
    "foreign bytes": (bytes(range(128, 256)), "x.yaml: not a text file"),
}


@pytest.mark.parametrize("fault", STUDY_FILE_FAULTS)
def test_a_damaged_study_file_is_one_line_and_writes_nothing(tmp_path, fault):
    content, message = STUDY_FILE_FAULTS[fault]
    study_file = tmp_path / "x.yaml"
    study_file.write_bytes(content if isinstance(content, bytes) else content.encode())
    before = tree(tmp_path)
    for mode in ([], ["--dry-run"], ["--report-only"]):
        result = run_module("trifinger_mj.study", ["--config", str(study_file), "--runs", str(tmp_path / "runs"),
                                                   *mode], tmp_path)
        assert_refused(result, message, tmp_path, before)
        assert result.returncode == 2 and result.stderr.startswith(f"study: {study_file}")


def test_cuda_on_a_torch_without_it_is_a_config_error_before_any_folder(tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this torch sees a GPU")
    result = run_cli([*TINY, "agent.device=cuda", f"out_dir={tmp_path / 'runs'}"], tmp_path, check=False)
    assert_refused(result, "config error: agent.device='cuda' was requested but torch.cuda.is_available() is False",
                   tmp_path, {})
    assert result.returncode == 2 and not (tmp_path / "runs").exists()
    assert "use agent.device='cpu'" in result.stderr


def test_a_run_that_diverges_before_its_first_checkpoint_says_it_has_none(tmp_path):
    result = run_cli([*TINY, "agent.lr=1e30", f"out_dir={tmp_path / 'runs'}", "quiet=true"], tmp_path, check=False)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 1 and len(lines) == 1 and lines[0].startswith("training stopped: "), result.stderr
    assert "no checkpoint was written yet" in lines[0] and "the last good checkpoint" not in lines[0]
    assert not list((tmp_path / "runs").rglob("latest.pt"))


def test_a_run_that_diverges_after_a_checkpoint_names_it(tmp_path):
    # lr 1e30 from the start diverges at once; a checkpoint at step 50 (before learning starts) comes first
    result = run_cli([*TINY, "agent.lr=1e30", "checkpoint_every=25", f"out_dir={tmp_path / 'runs'}", "quiet=true"],
                     tmp_path, check=False)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 1 and len(lines) == 1, result.stderr
    latest = next((tmp_path / "runs").rglob("latest.pt"))
    assert f"the last good checkpoint is {latest}" in lines[0]

