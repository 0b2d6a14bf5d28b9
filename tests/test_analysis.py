"""evaluate and analyze on synthetic sweeps and on a tiny real run: metrics, figures, report."""

import csv
import json

import numpy as np
import pytest

from trifinger_mj import analyze, evaluate
from trifinger_mj.evaluation import settle_times
from trifinger_mj.training import train

from helpers import tiny_config, tiny_task

pytestmark = pytest.mark.integration



def write_run(path, values, stage_switch=None, source_steps=0):
    path.mkdir(parents=True)
    with open(path / "episodes.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["env_step", "episode", "stage", "return", "length", "fractional_success",
                         "mean_fractional_success", "success", "wall_time"])
        for k, v in enumerate(values):
            step = (k + 1) * 100
            stage = int(stage_switch is not None and step > stage_switch)
            writer.writerow([step, k + 1, stage, 10 * v, 100, v, v, int(v > 0.9), k])
    summary = {"stage_switches": [stage_switch] if stage_switch else [],
               "transfer": {"mode": "whole" if source_steps else "none", "source_env_steps": source_steps}}
    (path / "summary.json").write_text(json.dumps(summary))


@pytest.fixture
def sweep(tmp_path):
    ramp = np.linspace(0, 1, 100)
    for seed in range(3):
        write_run(tmp_path / "transfer=none" / f"seed={seed}", ramp * 0.8)
        write_run(tmp_path / "transfer=whole" / f"seed={seed}", np.minimum(0.3 + ramp, 1.0), source_steps=2000)
        write_run(tmp_path / "curriculum=two_stage" / f"seed={seed}", np.full(100, 0.2), stage_switch=5000)
    return tmp_path


def test_metrics_against_the_baseline(sweep):
    runs = analyze.find_runs([sweep], "fractional_success")
    assert len(runs) == 9 and {r.condition for r in runs} == {"transfer=none", "transfer=whole", "curriculum=two_stage"}
    results = analyze.analyze(runs, "transfer=none", window=10, threshold=0.75, count_source_steps=False)
    whole, base, flat = results["transfer=whole"], results["transfer=none"], results["curriculum=two_stage"]
    ramp = np.linspace(0, 1, 100)
    expected_jump = np.mean(np.minimum(0.3 + ramp, 1.0)[:10]) - np.mean(0.8 * ramp[:10])
    assert whole["jump_start"][0] == pytest.approx(expected_jump)  # identical seeds: no spread, no interval
    assert np.isnan(whole["jump_start"][1]) and np.isnan(whole["jump_start"][2])
    assert base["jump_start"][0] == pytest.approx(0.0)
    assert whole["asymptotic_gain"][0] > 0.1
    assert whole["transfer_ratio"][0] > 1.0
    assert flat["reached"] == 0 and np.isnan(flat["time_to_threshold"][0])  # never reached, still reported
    assert base["reached"] == 3
    counted = analyze.analyze(runs, "transfer=none", window=10, threshold=0.75, count_source_steps=True)
    assert counted["transfer=whole"]["time_to_threshold"][0] == whole["time_to_threshold"][0] + 2000


def test_learning_speed_reads_training_and_evaluation_curves(sweep):
    run_dir = sweep / "transfer=none" / "seed=0"  # values 0.8 * ramp, episode k ends at step 100 (k + 1), k s
    with open(run_dir / "evaluations.csv", "w", newline="") as f:
        f.write("env_step,fractional_success_mean\n3000,0.2\n6000,0.6\n9000,0.5\n")
    run = analyze.find_runs([run_dir], "fractional_success")[0]
    speed = analyze.learning_speed(run, [0.5, 0.9], window=1)
    first = int(np.argmax(0.8 * np.linspace(0, 1, 100) >= 0.5))  # with a window of 1, the raw curve
    assert speed[0.5]["train_steps"] == 100 * (first + 1) and speed[0.5]["train_minutes"] == pytest.approx(first / 60)
    assert speed[0.5]["eval_steps"] == 6000 and speed[0.5]["eval_minutes"] == pytest.approx(59 / 60)
    assert speed[0.9] == {"train_steps": None, "train_minutes": None, "eval_steps": None, "eval_minutes": None}
    assert analyze.main([str(run_dir), "--levels", "0.5,0.9", "--window", "1"]) == 0
    assert "| transfer=none seed 0 |" in (run_dir / "analysis" / "report.md").read_text()
    with pytest.raises(SystemExit):
        analyze.main([str(run_dir), "--levels", "half"])


def test_target_stage_only_drops_earlier_stages(sweep):
    runs = analyze.find_runs([sweep / "curriculum=two_stage"], "fractional_success", target_stage_only=True)
    assert all(r.steps[0] == 100.0 and len(r.steps) == 50 for r in runs)


def test_unknown_baseline_and_empty_dirs(sweep, tmp_path):
    runs = analyze.find_runs([sweep], "return")
    with pytest.raises(ValueError, match="baseline condition 'scratch' not found"):
        analyze.analyze(runs, "scratch", 10, 0.5, False)
    (tmp_path / "empty").mkdir()
    assert analyze.main([str(tmp_path / "empty")]) == 2


def test_report_and_figures_from_a_synthetic_sweep(sweep, capsys):
    assert analyze.main([str(sweep), "--baseline", "transfer=none", "--threshold", "0.75", "--window", "10"]) == 0
    out = sweep / "analysis"
    report = (out / "report.md").read_text()
    assert "| transfer=whole | 3 |" in report and "never (0/3)" in report
    assert (out / "learning_curves.png").stat().st_size > 10_000
    assert json.loads((out / "metrics.json").read_text())["transfer=whole"]["seeds"] == 3


def test_evaluate_and_analyze_a_tiny_real_run(tmp_path, capsys):
    run = tmp_path / "sweep" / "task=goal" / "seed=0"
    train(tiny_config(task=tiny_task("goal")), run)
    assert evaluate.main([str(run), "--episodes", "2", "--splits", "in,ood,P0,P11"]) == 0
    results = json.loads((run / "eval" / "results.json").read_text())
    assert set(results["splits"]) == {"in", "ood", "P0", "P11"}
    assert results["splits"]["in"]["episodes"] == 2
    # The same seeds give the same numbers.
    assert evaluate.main([str(run), "--episodes", "2", "--splits", "in", "--out", str(tmp_path / "again"),
                          "--trace", "--sensitivity", "0,0.05"]) == 0
    again = json.loads((tmp_path / "again" / "results.json").read_text())
    assert again["splits"]["in"] == results["splits"]["in"]
    # The trace has a row per step, and its last step per episode is the episode's result.
    printed = capsys.readouterr().out
    assert "outcome settled" in printed and "at the last step (medians): block" in printed
    assert "actuators at their torque limit (mean share)" in printed
    assert (tmp_path / "again" / "trace.png").stat().st_size > 10_000
    with open(tmp_path / "again" / "trace.csv") as f:
        trace = list(csv.DictReader(f))
    with open(tmp_path / "again" / "per_episode.csv") as f:
        episodes = list(csv.DictReader(f))
    steps = round(tiny_task("goal").env["episode_seconds"] / 0.04)
    assert len(trace) == 2 * steps
    for episode in episodes:
        last = [row for row in trace if row["episode"] == episode["episode"]][-1]
        assert int(last["step"]) == steps
        assert float(last["fractional_success"]) == float(episode["fractional_success"])
    assert all(0.0 <= float(row["torque_limited"]) <= 1.0 for row in trace)
    # Start-pose sensitivity: unperturbed starts reproduce the reference episode exactly, closed loop and
    # replayed open loop; perturbed ones change it.
    with open(tmp_path / "again" / "sensitivity.csv") as f:
        sensitivity = list(csv.DictReader(f))
    assert [(r["scale"], r["loop"]) for r in sensitivity[:3]] == [
        ("0.0", "reference"), ("0.0", "closed"), ("0.0", "open")]
    assert len(sensitivity) == 1 + 2 * 2 * 2
    reference = sensitivity[0]["return"]
    assert all(r["return"] == reference for r in sensitivity if r["scale"] == "0.0")
    assert all(r["return"] != reference for r in sensitivity if r["scale"] == "0.05")
    assert "open-loop replay" in printed
    with pytest.raises(SystemExit):
        evaluate.main([str(run), "--sensitivity", "0.1,-1"])
    assert "noise scales >= 0 in rad, got '-1'" in capsys.readouterr().err
    # Another checkpoint's evaluation goes beside the final one, not over it.
    assert evaluate.main([str(run / "checkpoints" / "best.pt"), "--episodes", "1", "--splits", "in"]) == 0
    assert json.loads((run / "eval_best" / "results.json").read_text())["splits"]["in"]["episodes"] == 1
    assert json.loads((run / "eval" / "results.json").read_text()) == results
    assert analyze.main([str(tmp_path / "sweep"), "--metric", "return", "--baseline", "task=goal"]) == 0
    out = tmp_path / "sweep" / "analysis"
    assert (out / "learning_curves.png").exists() and (out / "evaluation.png").exists()
    assert "## Evaluation" in (out / "report.md").read_text()


def test_settle_times_is_when_fractional_success_stops_changing():
    def episode(k, values):
        return [{"episode": k, "time": 0.5 * (i + 1), "fractional_success": v} for i, v in enumerate(values)]

    trace = episode(0, [0.0, 0.5, 0.9, 0.905, 0.9]) + episode(1, [0.2, 0.2, 0.2]) + episode(2, [0.0, 0.8, 0.3])
    assert settle_times(trace) == [1.5, 0.5, 1.5]


def _with_value(text: str, line: int, column: int, value: str) -> str:
    lines = text.splitlines(keepends=True)
    fields = lines[line - 1].split(",")
    fields[column] = value
    lines[line - 1] = ",".join(fields)
    return "".join(lines)


@pytest.mark.parametrize("damage, message", [
    (lambda text: "garbage,header\r\n" + text.split("\n", 1)[1],
     "line 1: the header lacks the column(s) env_step, stage, wall_time, fractional_success; expected a header naming"),
    (lambda text: text.replace(",wall_time", "", 1), "line 1: the header lacks the column(s) wall_time"),
    (lambda text: _with_value(text, 3, 5, "abc"), "line 3: fractional_success is 'abc', expected a number"),
    (lambda text: _with_value(text, 4, 0, "3.5e2"), "line 4: env_step is '3.5e2', expected an integer"),
    (lambda text: "".join(text.splitlines(keepends=True)[:5]) + "7,7\r\n" + "".join(text.splitlines(keepends=True)[5:]),
     "line 6: 2 values where the header names 9 columns"),
])
def test_a_malformed_episode_log_is_one_line_naming_the_file_the_line_and_what_was_expected(sweep, capsys, damage,
                                                                                            message):
    path = sweep / "transfer=whole" / "seed=1" / "episodes.csv"
    path.write_text(damage(path.read_text()))
    assert analyze.main([str(sweep), "--baseline", "transfer=none"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"analyze: {path}, line ") and message in err[0], err


def test_a_last_row_cut_short_by_a_crash_is_left_out_with_a_warning(sweep, capsys):
    path = sweep / "transfer=whole" / "seed=1" / "episodes.csv"
    path.write_bytes(path.read_bytes()[:-9])  # the crash came in the middle of the 100th episode's row
    assert analyze.main([str(sweep), "--baseline", "transfer=none"]) == 0
    assert f"warning: {path}, line 101: the last row is cut short" in capsys.readouterr().err
    run = next(r for r in analyze.find_runs([sweep], "fractional_success") if r.path == path.parent)
    assert len(run.steps) == 99


def test_evaluate_errors(tmp_path, capsys):
    assert evaluate.main([str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err == f"evaluate: {tmp_path / 'missing'} does not exist: give a run's folder (runs/<condition>/seed=K) or " \
                  "a checkpoint file\n"  # named as typed, not as transfer.source
    assert evaluate.main([str(tmp_path)]) == 2
    assert f"evaluate: {tmp_path} is a folder without checkpoints/final.pt or checkpoints/latest.pt" in \
        capsys.readouterr().err
    run = tmp_path / "run"
    train(tiny_config(total_steps=100), run)
    assert evaluate.main([str(run), "--splits", "in,P12"]) == 2
    assert "unknown split(s) ['P12']" in capsys.readouterr().err
    broken = tmp_path / "broken.pt"
    broken.write_bytes(b"not a checkpoint")
    assert evaluate.main([str(broken)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"evaluate: {broken} is not a readable checkpoint") and len(err.splitlines()) == 1
    assert evaluate.main([str(run), "--joint-noise", "-0.1"]) == 2
    assert "--joint-noise must be >= 0, got -0.1" in capsys.readouterr().err
    assert evaluate.main([str(run), "--episodes", "1", "--joint-noise", "0.05", "--splits", "in"]) == 0
    assert json.loads((run / "eval" / "results.json").read_text())["meta"]["initial_joint_noise"] == 0.05


def test_curriculum_start_and_threshold_are_taken_on_the_final_stage(tmp_path):
    easy_then_target = np.r_[np.full(50, 0.9), np.linspace(0, 1, 50)]  # stage 0 until step 5000
    write_run(tmp_path / "curriculum=two_stage" / "seed=0", easy_then_target, stage_switch=5000)
    run = analyze.find_runs([tmp_path], "fractional_success")[0]
    seed = analyze.per_seed_metrics(run, window=10, threshold=0.75, count_source_steps=False)
    assert seed["start"] == pytest.approx(np.mean(np.linspace(0, 1, 50)[:10]))  # not the easy stage's 0.9
    expected = metrics_first_full_window(np.linspace(0, 1, 50), 10, 0.75)
    assert seed["time_to_threshold"] == 5000 + 100 * (expected + 1)  # counted from the run's start
    assert analyze.learning_speed(run, [0.75], 10)[0.75]["train_steps"] == seed["time_to_threshold"]


def metrics_first_full_window(values, window, threshold):
    means = np.convolve(values, np.ones(window) / window, mode="valid")
    return int(np.argmax(means >= threshold)) + window - 1


def test_runs_that_never_reach_the_threshold_count_with_their_length(tmp_path):
    write_run(tmp_path / "c" / "seed=0", np.linspace(0, 1, 100))  # reaches 0.75
    write_run(tmp_path / "c" / "seed=1", np.full(100, 0.1))  # never: counts as its 10,000 steps
    runs = analyze.find_runs([tmp_path], "fractional_success")
    result = analyze.analyze(runs, None, window=10, threshold=0.75, count_source_steps=False)["c"]
    reached_at = 100 * (metrics_first_full_window(np.linspace(0, 1, 100), 10, 0.75) + 1)
    assert result["reached"] == 1 and result["time_to_threshold"][0] == pytest.approx((reached_at + 10_000) / 2)
    assert analyze.main([str(tmp_path), "--threshold", "0.75", "--window", "10"]) == 0
    assert f">= {result['time_to_threshold'][0]:.0f}" in (tmp_path / "analysis" / "report.md").read_text()


def test_a_curriculum_run_that_never_reached_its_final_stage_has_no_target_metrics(tmp_path):
    write_run(tmp_path / "three" / "seed=0", np.full(100, 0.9), stage_switch=5000)  # stages 0 and 1 only
    summary_path = tmp_path / "three" / "seed=0" / "summary.json"
    summary = json.loads(summary_path.read_text())
    summary["curriculum_stages"] = ["preliminary", "intermediate", "advanced"]
    summary_path.write_text(json.dumps(summary))
    run = analyze.find_runs([tmp_path], "fractional_success")[0]
    assert run.target_stage == 2
    seed = analyze.per_seed_metrics(run, window=10, threshold=0.5, count_source_steps=False)
    assert np.isnan(seed["start"]) and seed["time_to_threshold"] is None  # 0.9 on stage 1 does not count
    assert analyze.find_runs([tmp_path], "fractional_success", target_stage_only=True) == []


def test_the_baseline_against_itself_is_exactly_no_difference(sweep):
    runs = analyze.find_runs([sweep], "fractional_success")
    base = analyze.analyze(runs, "transfer=none", window=10, threshold=0.75, count_source_steps=False)["transfer=none"]
    assert base["jump_start"] == (0.0, 0.0, 0.0) and base["transfer_ratio"] == (1.0, 1.0, 1.0)
