"""A run folder stays consistent through any sequence of launches, kills, reruns and extensions: one process
per folder, a refused launch that changes nothing, no process left behind by a killed sweep, the same folder
for a run and its sweep, extension in place, TensorBoard without duplicates."""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from trifinger_mj.run_lock import RunFolderBusy, RunLock, holder
from trifinger_mj.run_log import CsvLog
from trifinger_mj.training import train

from helpers import (CONF, TINY, assert_config_error, crash_at, descendants, hold_lock, read_csv, run_cli,
                     tensorboard_steps, tiny_config, tree, wait_until_gone)

pytestmark = pytest.mark.system



def test_a_second_process_fails_at_once_and_a_killed_ones_lock_is_taken_over(tmp_path):
    holder = hold_lock(tmp_path)
    try:
        start = time.monotonic()
        with pytest.raises(RunFolderBusy, match=rf"{tmp_path} is in use by pid {holder.pid} on "):
            train(tiny_config(), tmp_path)
        assert time.monotonic() - start < 5  # at once, without waiting
        assert not (tmp_path / "episodes.csv").exists()
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert (tmp_path / "run.lock").exists()  # the killed process left its file, not its lock
    assert train(tiny_config(), tmp_path)["env_steps"] == 300
    with RunLock(tmp_path), RunLock(tmp_path / "other"):
        pass  # released after a run, and per folder


def test_the_cli_refuses_a_busy_folder_without_touching_it(tmp_path):
    run_cli([*TINY, f"out_dir={tmp_path}"], tmp_path)
    run_dir = next(tmp_path.rglob("summary.json")).parent
    holder = hold_lock(run_dir)
    before = tree(tmp_path)
    try:
        busy = run_cli([*TINY, "total_steps=300", f"out_dir={tmp_path}"], tmp_path, check=False)
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    lines = busy.stderr.strip().splitlines()
    assert busy.returncode == 1 and len(lines) == 1, busy.stderr
    assert lines[0].startswith(f"cannot train: {run_dir} is in use by pid {holder.pid}") and "still running" in lines[0]
    assert tree(tmp_path) == before  # .hydra/overrides.yaml too: it still says total_steps=200


def test_a_refused_launch_leaves_every_folder_as_it_found_it(tmp_path):
    # A population's member seed=1 is training elsewhere; neither a single run of that seed, nor a sweep over
    # it, nor the population (with seed=0's folder not there yet) may write anything anywhere.
    run_cli([*TINY, "population=2", f"out_dir={tmp_path}"], tmp_path)
    first, second = sorted(p.parent for p in tmp_path.rglob("summary.json"))
    holder = hold_lock(second)
    try:
        before = tree(tmp_path)
        single = run_cli([*TINY, "seed=1", "total_steps=300", f"out_dir={tmp_path}"], tmp_path, check=False)
        assert single.returncode == 1 and f"cannot train: {second} is in use by pid {holder.pid}" in single.stderr
        assert tree(tmp_path) == before  # no .hydra/ in the member's folder
        sweep = run_cli(["-m", "seed=0,1", *TINY, "total_steps=300", f"out_dir={tmp_path}"], tmp_path, check=False)
        assert sweep.returncode == 1 and f"cannot train (job seed=1): {second} is in use" in sweep.stderr
        assert tree(tmp_path) == before  # seed=0 was not extended either, and no multirun.yaml
        shutil.rmtree(first)
        before = tree(tmp_path)
        population = run_cli([*TINY, "population=2", "total_steps=300", f"out_dir={tmp_path}"], tmp_path, check=False)
        assert population.returncode == 1 and f"{second} is in use by pid {holder.pid}" in population.stderr
        assert tree(tmp_path) == before and not first.exists()
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()


def test_a_population_members_config_error_leaves_no_folder(tmp_path):
    run_cli([*TINY, f"out_dir={tmp_path}/source"], tmp_path)  # seed 0 only: seed 1's source is missing
    condition = next(Path(tmp_path, "source").rglob("summary.json")).parents[1]
    target = [*TINY, "population=2", "transfer=whole", f"transfer.source='{condition}/seed=${{seed}}'",
              f"out_dir={tmp_path}/target"]
    result = run_cli(target, tmp_path, check=False)
    assert_config_error(result, f"population member seed=1: transfer.source='{condition}/seed=1' does not exist")
    assert not Path(tmp_path, "target").exists()
    # where the job checks itself, after Hydra has made seed=0's folder, that folder goes again
    result = run_cli(["~hydra.callbacks.check_config", *target], tmp_path, check=False)
    assert_config_error(result, f"transfer.source='{condition}/seed=1' does not exist")
    assert not any(Path(tmp_path, "target").iterdir())


def test_a_damaged_checkpoint_is_one_line_saying_what_to_do_and_changes_nothing(tmp_path):
    run_cli([*TINY, f"out_dir={tmp_path}"], tmp_path)
    run_dir = next(tmp_path.rglob("summary.json")).parent
    latest = run_dir / "checkpoints" / "latest.pt"
    latest.write_bytes(latest.read_bytes()[:3000])  # truncated
    before = tree(tmp_path)
    for checks in ([], ["~hydra.callbacks.check_config"]):  # before Hydra makes anything, and in the job itself
        result = run_cli([*checks, *TINY, "total_steps=300", f"out_dir={tmp_path}"], tmp_path, check=False)  # resumes
        lines = result.stderr.strip().splitlines()
        assert result.returncode == 2 and len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
        assert lines[0].startswith(f"cannot train: {latest} is not a readable checkpoint")
        assert lines[0].endswith(f"copy {run_dir / 'checkpoints' / 'best.pt'} (env step 200) over it to resume from "
                                 "there, or delete it to start the run over")
        assert (run_dir / "checkpoints" / "final.pt").exists() and (run_dir / "summary.json").exists()
        if not checks:
            assert tree(tmp_path) == before


def test_a_killed_sweep_takes_its_workers_down_with_it(tmp_path):
    # kill -9 of a parallel sweep's process: its joblib workers stop within a second or so, each run with a
    # checkpoint (they stop as SIGTERM stops a run), instead of training on under PID 1.
    output = tmp_path / "sweep.log"
    sweep = subprocess.Popen([sys.executable, "-m", "trifinger_mj.train", "-m", "hydra/launcher=local", "seed=0,1", *TINY,
                              "total_steps=1000000", "quiet=true", f"out_dir={tmp_path / 'runs'}"], cwd=tmp_path,
                             stdout=open(output, "w"), stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 240
    while len(list(tmp_path.rglob("episodes.csv"))) < 2:  # both jobs are training
        assert sweep.poll() is None and time.monotonic() < deadline, output.read_text()
        time.sleep(0.2)
    processes = descendants(sweep.pid)
    sweep.kill()
    sweep.wait()
    assert wait_until_gone(processes, 30) == []
    for log in sorted(tmp_path.rglob("train.log")):
        assert "stopped by signal 15" in log.read_text().splitlines()[-1], log
        assert holder(log.parent) is None and (log.parent / "checkpoints" / "latest.pt").is_file()


def test_a_log_row_cut_short_by_a_crash_is_dropped_on_resume(tmp_path):
    path = tmp_path / "episodes.csv"
    path.write_bytes(b"env_step,episode\r\n25,1\r\n50,2\r\n7")  # killed while writing 75,3
    CsvLog(path, ("env_step", "episode"), keep_until=100).close()
    assert path.read_bytes() == b"env_step,episode\r\n25,1\r\n50,2\r\n"


def test_a_population_refuses_if_any_member_folder_is_busy(tmp_path):
    run_cli([*TINY, "population=2", f"out_dir={tmp_path}"], tmp_path)
    first, second = sorted(p.parent for p in tmp_path.rglob("summary.json"))
    rows = (first / "episodes.csv").read_text()
    holder = hold_lock(second)
    try:
        busy = run_cli([*TINY, "total_steps=300", "population=2", f"out_dir={tmp_path}"], tmp_path, check=False)
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert busy.returncode == 1 and f"{second} is in use by pid" in busy.stderr
    assert (first / "episodes.csv").read_text() == rows  # no member started


def test_a_larger_total_steps_extends_the_run_in_its_folder(tmp_path):
    run_cli([*TINY, f"out_dir={tmp_path}"], tmp_path)
    run_dir = next(tmp_path.rglob("summary.json")).parent
    # save_replay is a run-time setting: the same folder, and from now on the buffer is checkpointed with it
    longer = run_cli([*TINY, "total_steps=300", "save_replay=true", f"out_dir={tmp_path}"], tmp_path)
    assert "already finished" not in longer.stdout and "resuming" in longer.stderr
    assert [p.parent for p in tmp_path.rglob("summary.json")] == [run_dir]
    assert (run_dir / "checkpoints" / "replay.pt").is_file()
    steps = [int(r["env_step"]) for r in read_csv(run_dir / "episodes.csv")]
    assert steps == list(range(25, 301, 25))  # continued from 200, no restart, no duplicates
    assert yaml.safe_load((run_dir / "config.yaml").read_text())["total_steps"] == 300
    shorter = run_cli([*TINY, "total_steps=250", f"out_dir={tmp_path}"], tmp_path)
    assert "already finished at 300 env steps (asked for 250)" in shorter.stdout
    assert yaml.safe_load((run_dir / "config.yaml").read_text())["total_steps"] == 300  # not rewritten


def test_a_rerun_sweep_resumes_its_runs_in_the_single_run_folders(tmp_path):
    run_cli(["-m", "seed=0,1", *TINY, f"out_dir={tmp_path}"], tmp_path)
    runs = sorted(p.parent for p in tmp_path.rglob("summary.json"))
    assert [p.name for p in runs] == ["seed=0", "seed=1"] and runs[0].parent.parent == tmp_path
    again = run_cli(["-m", "seed=0,1", *TINY, f"out_dir={tmp_path}"], tmp_path)
    assert again.stdout.count("already finished") == 2
    single = run_cli([*TINY, "seed=1", f"out_dir={tmp_path}"], tmp_path)
    assert "already finished" in single.stdout


def test_population_setting_trains_one_folder_per_seed(tmp_path):
    run_cli([*TINY, "seed=3", "population=2", f"out_dir={tmp_path}"], tmp_path)
    runs = sorted(p.parent.name for p in tmp_path.rglob("summary.json"))
    assert runs == ["seed=3", "seed=4"]
    condition = next(tmp_path.rglob("summary.json")).parents[1]
    for name in runs:
        record = yaml.safe_load((condition / name / "config.yaml").read_text())
        assert record["seed"] == int(name.split("=")[1])
    assert run_cli([*TINY, "seed=4", f"out_dir={tmp_path}"], tmp_path).stdout.count("already finished") == 1
    bad = run_cli([*TINY, "population=0", f"out_dir={tmp_path}/bad"], tmp_path, check=False)
    assert bad.returncode == 2 and "population=0 is invalid: it must be a positive integer" in bad.stderr


def test_a_run_killed_before_its_first_checkpoint_leaves_no_duplicate_points(tmp_path, monkeypatch):
    crash_at(monkeypatch, 50, tiny_config(), tmp_path)
    time.sleep(1.1)  # event files are ordered by their creation second (see test_training)
    train(tiny_config(), tmp_path)
    steps = tensorboard_steps(tmp_path, "train/critic_loss")
    assert steps == sorted(set(steps)) and steps[0] == 50


def test_train_log_tensorboard_texts_and_hparams(tmp_path):
    train(tiny_config(quiet=True), tmp_path)
    log = (tmp_path / "train.log").read_text()
    assert "[ 16.7%] step 50/300" in log and "finished 300 env steps" in log
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tmp_path / "tb"))
    events.Reload()
    texts = events.Tags()["tensors"]
    assert "config/text_summary" in texts and "curriculum/stage_name/text_summary" in texts
    assert "final/fractional_success_mean" in events.Tags()["scalars"]
    from tensorboard.backend.event_processing.event_file_loader import EventFileLoader

    plugins = {value.metadata.plugin_data.plugin_name for path in (tmp_path / "tb").glob("events.*")
               for event in EventFileLoader(str(path)).Load() for value in event.summary.value}
    assert "hparams" in plugins  # the settings and final metrics, in the run's own event file


def test_population_members_resolve_their_own_transfer_source(tmp_path):
    run_cli([*TINY, "population=2", f"out_dir={tmp_path}/source"], tmp_path)
    condition = next(Path(tmp_path, "source").rglob("summary.json")).parents[1]
    run_cli([*TINY, "population=2", "transfer=policy", "transfer.critic_pretrain=100",
             f"transfer.source='{condition}/seed=${{seed}}'",
             f"out_dir={tmp_path}/target"], tmp_path)
    import json

    for summary in sorted(Path(tmp_path, "target").rglob("summary.json")):
        seed = summary.parent.name
        assert f"/{seed}/checkpoints/final.pt" in json.loads(summary.read_text())["transfer"]["checkpoint"]


def test_a_rerun_population_fine_tune_keeps_each_members_own_source(tmp_path):
    # transfer.source=".../seed=${seed}" is each member's own source; the check before a multirun launch once
    # filled in the launch's seed for every member and refused to resume member seed=1.
    run_cli(["-m", "seed=0,1", *TINY, f"out_dir={tmp_path}/src"], tmp_path)
    source = next((tmp_path / "src").rglob("seed=0")).parent
    fine_tune = ["-m", *TINY, "transfer=whole_paper", "transfer.zero_shot_episodes=0", "population=2", "seed=0",
                 f'transfer.source="{source}/seed=${{seed}}"', f"out_dir={tmp_path}/ft"]
    run_cli(fine_tune, tmp_path)
    for name in ("seed=0", "seed=1"):
        record = yaml.safe_load(next((tmp_path / "ft").rglob(f"{name}/config.yaml")).read_text())
        assert record["transfer"]["source"] == f"{source}/{name}"
    again = run_cli(fine_tune, tmp_path)
    assert again.stdout.count("already finished") == 2


def test_the_check_before_a_multirun_sees_each_members_own_source():
    # What on_multirun_start checks: the jobs as the basic sweeper launches them, ${seed} still unresolved.
    from hydra import compose, initialize_config_dir
    from trifinger_mj.preflight import member_record, sweep_jobs

    overrides = [*TINY, "transfer=whole_paper", "population=2", "seed=0", 'transfer.source="/src/seed=${seed}"']
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        config = compose("config", overrides=overrides, return_hydra_config=True)
        jobs = sweep_jobs(config)
        assert len(jobs) == 1
        sources = [member_record(jobs[0][1], seed)["transfer"]["source"] for seed in (0, 1)]
    assert sources == ["/src/seed=0", "/src/seed=1"]
