"""The fine-tuning experiment's measures on synthetic run folders (the learning itself is measured by
`python -m trifinger_mj.bench finetune`, not asserted here)."""

import csv
import json
import sys

import pytest

from trifinger_mj.bench import finetune

pytestmark = pytest.mark.unit


def _run(folder, zero_shot, episodes, evaluations, eval_every=2500):
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps({
        "transfer": {"zero_shot": {"fractional_success_mean": zero_shot}},
        "final_eval": {"fractional_success_mean": evaluations[-1]}}))
    with (folder / "episodes.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["env_step", "fractional_success"])
        writer.writerows(episodes)
    with (folder / "evaluations.csv").open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["env_step", "fractional_success_mean"])
        writer.writerow([0, zero_shot])  # the zero-shot row comes first
        writer.writerows((eval_every * (k + 1), v) for k, v in enumerate(evaluations))


def test_bins_and_the_keep_criterion(tmp_path):
    base = finetune.run_folder(tmp_path, "fixed", "paper") / "cond"
    # seed 0: episodes ending in bins (0, 2.5k] and (2.5k, 5k]; seed 1 lower in the second bin
    _run(base / "seed=0", 0.9, [(1000, 0.8), (2500, 1.0), (4000, 0.8)], [0.9, 0.8])
    _run(base / "seed=1", 0.7, [(2000, 0.6), (5000, 0.4)], [0.5, 0.7])
    assert finetune.binned(base / "seed=0" / "episodes.csv", 5000) == [pytest.approx(0.9), pytest.approx(0.8)]
    result = finetune.measure(tmp_path, "fixed", "paper", 5000)
    assert result["seeds"] == 2 and result["zero_shot"] == pytest.approx(0.8)
    assert result["first_bin"] == pytest.approx(0.75) and result["lowest_bin"] == pytest.approx(0.6)
    assert result["keeps"] is False  # 0.6 < 0.8 x 0.8
    assert result["lowest_eval"] == pytest.approx(0.7) and result["keeps_eval"] is True  # 0.7 >= 0.64
    assert finetune.measure(tmp_path, "fixed", "replay", 5000) is None  # nothing run


def test_the_command_trains_a_population_from_the_source_with_the_studys_schedule(tmp_path):
    cmd = finetune.command(tmp_path / "src", tmp_path / "out", "mass", "replay_lr", 3, 15000, 5000)
    assert "eval.every=5000" in cmd and "task=mass" in cmd and "transfer.replay=true" in cmd and "population=3" in cmd
    assert "agent.lr=0.00055" in cmd and "agent.lr_final=0.0005005" in cmd  # lr x (1 - 0.9 x 15 k / 150 k)
    assert not any(c.startswith("lr=") for c in cmd)
    # the critic as the source's unless the variant names its own
    assert "agent.critic_layer_norm=false" in cmd
    assert "agent.critic_layer_norm=true" in finetune.command(tmp_path / "src", tmp_path / "out", "mass", "replay_lr",
                                                              3, 15000, 5000, source_layer_norm=True)
    own = finetune.command(tmp_path / "src", tmp_path / "out", "mass", "policy_layer_norm_fade", 3, 15000, 5000)
    assert [c for c in own if c.startswith("agent.critic_layer_norm")] == ["agent.critic_layer_norm=true"]


def test_bad_arguments_are_refused(tmp_path, capsys):
    with pytest.raises(SystemExit):
        finetune.main(["--source", str(tmp_path), "--variants", "paper,magic"])
    assert "unknown variant(s) ['magic']" in capsys.readouterr().err


def test_two_definitions_of_a_variant_are_not_mixed(tmp_path):
    for condition in ("old", "new"):
        _run(finetune.run_folder(tmp_path, "fixed", "paper") / condition / "seed=0", 0.9, [(2500, 0.9)], [0.9])
    with pytest.raises(SystemExit, match="holds 2 condition folders"):
        finetune.measure(tmp_path, "fixed", "paper", 2500)


def test_evaluations_sparser_than_the_bins_land_on_their_own_steps(tmp_path):
    base = finetune.run_folder(tmp_path, "mass", "paper") / "cond"
    _run(base / "seed=0", 0.5, [(2500, 0.4), (5000, 0.5), (7500, 0.6), (10000, 0.7)], [0.45, 0.65], eval_every=5000)
    result = finetune.measure(tmp_path, "mass", "paper", 10000)
    assert result["eval_steps"] == [5000, 10000] and result["lowest_eval"] == pytest.approx(0.45)
    assert result["late_evals"] == [pytest.approx(0.65)]  # only 10 k lies in the last 40 % of 10 k steps
    assert "0.65 (0.65)" in finetune.table([result])
    finetune.write_results([result], tmp_path / "results")
    with (tmp_path / "results" / "curves.csv").open() as f:
        rows = [(int(r["env_step"]), r["evaluation"]) for r in csv.DictReader(f)]
    assert rows == [(2500, ""), (5000, "0.4500"), (7500, ""), (10000, "0.6500")]
    finetune.figure([result], tmp_path / "figure.png")
    assert (tmp_path / "figure.png").stat().st_size > 0


def test_an_eval_interval_that_does_not_divide_the_steps_is_refused(tmp_path, capsys):
    with pytest.raises(SystemExit):
        finetune.main(["--source", str(tmp_path), "--steps", "10000", "--eval-every", "3000", "--report-only",
                       "--out", str(tmp_path / "out")])
    assert "--eval-every=3000 must be a positive divisor of --steps=10000" in capsys.readouterr().err


def test_a_run_resumes_exactly_and_stops_with_the_bench(tmp_path, capsys):
    # the buffer is checkpointed, so a stopped bench resumes its runs where they were
    assert "save_replay=true" in finetune.command(tmp_path / "src", tmp_path, "size", "paper", 3, 20_000, 2500)
    # each run is told to watch this process (trifinger_mj/lifetime.py): it stops when the bench dies
    watches_us = ("import os, sys; "
                  "sys.exit(0 if os.environ.get('TRIFINGER_MJ_LAUNCHER', '').endswith(f':{os.getppid()}') else 3)")
    finetune.run_all([("fixed", "paper", [sys.executable, "-c", watches_us])], 1, tmp_path / "logs")
    assert "finished fixed/paper" in capsys.readouterr().out
