"""The study's claims (trifinger_mj.study.claims) and report on synthetic exported runs whose answers are known:
each endpoint computed as stated, the pairing, the verdict rules, and the report's rows."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from trifinger_mj import analyze, stats
from trifinger_mj.paths import data_dir
from trifinger_mj.study import claims
from trifinger_mj.study import report as study_report
from trifinger_mj.study.definition import load_study
from trifinger_mj.study.export import CURVE_FIELDS, binned_curve

pytestmark = pytest.mark.unit

SMALL = data_dir("conf") / "study" / "small.yaml"
EPISODES, STEPS = 400, 125  # a 50 k-step budget of 125-step episodes


def write_run(folder: Path, curve, switches=(), zero_shot=None, evaluation=None, source_steps=0) -> None:
    """An exported run: a curve of per-episode values, in bins of 4 episodes, with its summary and evaluation."""
    folder.mkdir(parents=True, exist_ok=True)
    stages = [sum(STEPS * (k + 1) > s for s in switches) for k in range(len(curve))]
    rows = [{"env_step": STEPS * (k + 1), "stage": stages[k], "fractional_success": v, "mean_fractional_success": v,
             "success": 0, "return": 0.0, "length": STEPS, "wall_time": k} for k, v in enumerate(curve)]
    with open(folder / "curve.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, CURVE_FIELDS)
        writer.writeheader()
        writer.writerows(binned_curve([{k: str(v) for k, v in r.items()} for r in rows], 4, 250))
    names = ["preliminary", "intermediate", "advanced"][-(len(switches) + 1):]
    transfer = {"mode": "whole" if source_steps else "none", "source_env_steps": source_steps}
    if zero_shot is not None:
        transfer["zero_shot"] = {"fractional_success_mean": zero_shot, "success_mean": 0.0, "episodes": 100.0}
    summary = {"env_steps": STEPS * len(curve), "stage_switches": list(switches), "curriculum_stages": names,
               "transfer": transfer}
    (folder / "summary.json").write_text(json.dumps(summary))
    if evaluation:
        (folder / "eval").mkdir(exist_ok=True)
        splits = {s: {"fractional_success_mean": v, "success_mean": 0.0, "episodes": 100} for s, v in evaluation.items()}
        (folder / "eval" / "results.json").write_text(json.dumps({"meta": {}, "splits": splits}))


SWITCH_2, SWITCHES_3 = [STEPS * 160], [STEPS * 52, STEPS * 160]  # small.yaml's 0.4 and (0.13, 0.4) of 400 episodes


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    """Goal-task results of the small study's conditions, 5 seeds, with known answers: whole starts high and
    ends higher (jump start and asymptote: agrees), policy equals scratch (no gain: agrees), across-task whole
    equals whole (matches: agrees), across-task policy spreads over seeds far wider than the margin
    (matches: inconclusive), the 3-stage curriculum ends well below the 2-stage one (3-stage better:
    disagrees), the 2-stage curriculum drops from 0.6 to 0.1 at its switch, the 3-stage one hardly at all."""
    root = tmp_path_factory.mktemp("synthetic")
    rng = np.random.default_rng(1)
    ramp = np.linspace(0.0, 0.6, EPISODES)

    def noisy(curve, scale=0.02):
        return np.clip(curve + rng.normal(0, scale, len(curve)), 0, 1)

    dropped = np.r_[np.full(160, 0.6), np.linspace(0.1, 0.6, EPISODES - 160)]
    for seed in range(5):
        offset = [-0.25, -0.12, 0.0, 0.12, 0.25][seed]
        runs = {  # name: (curve, switches, zero-shot, ood evaluation)
            "scratch": (noisy(ramp), (), 0.0, 0.4),
            "policy": (noisy(ramp), (), 0.3, 0.4),
            "whole": (noisy(np.linspace(0.5, 0.85, EPISODES)), (), 0.5, 0.6),
            "across_whole": (noisy(np.linspace(0.5, 0.85, EPISODES)), (), 0.5, 0.6),
            "across_policy": (noisy(np.clip(ramp + offset, 0, 1)), (), 0.3, 0.4),
            "two_stage_middle": (noisy(dropped), SWITCH_2, 0.0, 0.4),
            "three_stage": (noisy(ramp * 0.2), SWITCHES_3, 0.0, 0.4),
        }
        for name, (curve, switches, zero_shot, ood) in runs.items():
            ood += rng.normal(0, 0.01)
            source = {"whole": 200_000, "policy": 200_000, "across_whole": 20_000, "across_policy": 20_000}.get(name, 0)
            write_run(root / "results" / "goal" / name / f"seed={seed}", curve, switches,
                      zero_shot + rng.normal(0, 0.01), {"in": ood + 0.1, "ood": ood}, source)
    # an export from before a budget change: left out of the comparisons, and named in the report
    write_run(root / "results" / "goal" / "scratch" / "seed=5", np.ones(EPISODES // 2), (), 0.0, {"in": 1, "ood": 1})
    raw = yaml.safe_load(SMALL.read_text())
    raw["tasks"]["goal"]["total_steps"] = STEPS * EPISODES  # size and mass: not run
    raw["seeds"] = [0, 1, 2, 3, 4]
    path = root / "small_synthetic.yaml"
    path.write_text(yaml.safe_dump(raw))
    return root, load_study(path)


def test_endpoints_are_computed_as_stated(synthetic):
    root, study = synthetic
    data = study_report.load_task(study, root / "results", "goal")
    e = data.endpoints
    assert sorted(e.values["scratch"]) == [0, 1, 2, 3, 4]  # seed 5, of another budget, is left out
    run = data.runs["scratch"][0]
    late = (run.steps > 0.7 * STEPS * EPISODES)  # the last 30 % of the budget: whole bins of 4 episodes
    assert e.values["scratch"][0]["late"] == pytest.approx(run.values[late].mean())
    assert e.values["whole"][0]["jump"] == pytest.approx(data.runs["whole"][0].summary["transfer"]["zero_shot"]
                                                         ["fractional_success_mean"])
    assert e.values["whole"][0]["ood"] == pytest.approx(data.runs["whole"][0].evaluation["ood"]["fractional_success_mean"])
    # ttt: from the first step on the target task to 0.8 x the baseline's mean late level; a curriculum counts
    # from its switch
    assert e.threshold == pytest.approx(0.8 * np.mean([v["late"] for v in e.values["scratch"].values()]))
    two = data.runs["two_stage_middle"][0]
    after = two.steps > SWITCH_2[0]
    smoothed = np.convolve(two.values[after], np.ones(20) / 20, mode="valid")
    first = int(np.argmax(smoothed >= e.threshold)) + 19
    assert e.values["two_stage_middle"][0]["ttt"] == pytest.approx(two.steps[after][first] - SWITCH_2[0])
    # drop: the mean over 5 k steps before the switch minus the 5 k after; 0.6 before, about 0.16 after
    drop = e.values["two_stage_middle"][0]["drop"]
    before = two.values[(two.steps > SWITCH_2[0] - 5000) & (two.steps <= SWITCH_2[0])].mean()
    assert drop == pytest.approx(before - two.values[(two.steps > SWITCH_2[0]) & (two.steps <= SWITCH_2[0] + 5000)].mean())
    assert 0.35 < drop < 0.55
    rows = e.switches["three_stage"][0]
    assert [r["switch"] for r in rows] == SWITCHES_3 and e.values["three_stage"][0]["first_drop"] == rows[0]["drop"]


def test_pairing_follows_what_seeds_share(synthetic):
    _, study = synthetic
    shares = lambda a, b: claims.shares_seeds(study.conditions, a, b)  # noqa: E731
    assert shares("whole", "policy")  # one source agent per seed
    assert shares("two_stage_middle", "three_stage")  # one first stage per seed
    assert not shares("whole", "scratch") and not shares("whole", "across_whole")  # nothing shared
    assert not shares("two_stage_middle", "scratch")


def test_verdicts_on_known_answers(synthetic):
    root, study = synthetic
    results = study_report.claim_results(study, root / "results")
    assert results["3"].verdict == "agrees"  # whole-model jump start on task 2
    assert results["5"].verdict == "agrees"  # higher asymptote
    assert results["7"].verdict == "agrees"  # policy-only: no gain
    assert results["12"].verdict == "agrees"  # across-task matches within-task
    assert results["13"].verdict == "inconclusive"  # too spread over seeds to say
    assert results["13"].result.comparison.detectable > results["13"].result.margin
    assert results["26"].verdict == "disagrees"  # the 3-stage curriculum is worse than the 2-stage here
    assert results["26"].result.comparison.test == "paired"
    assert results["42"].verdict == "agrees"  # fine-tuning generalizes at least as well out of distribution
    assert results["5"].result.comparison.test == "Welch"
    assert results["1"].verdict == "not run yet"  # task 1 is not in this study


def test_the_interval_of_a_claim_is_the_t_interval_of_its_seeds(synthetic):
    root, study = synthetic
    data = study_report.load_task(study, root / "results", "goal").endpoints
    result = study_report.claim_results(study, root / "results")["5"].result
    reference = stats.welch(list(data.of("whole", "late").values()), list(data.of("scratch", "late").values()))
    assert (result.comparison.low, result.comparison.high) == pytest.approx((reference.low, reference.high))
    assert result.margin == pytest.approx(0.2 * np.mean(list(data.of("scratch", "late").values())))


def _result(lo: float, hi: float, margin: float = 0.1) -> claims.Result:
    comparison = stats.Comparison("Welch", (lo + hi) / 2, lo, hi, 0.5, 0.2, 0.05, 8.0, 5, 5, 0.5, 0.5)
    return claims.Result("late", "a", "b", comparison, margin, 0.5)


@pytest.mark.parametrize("kind, lo, hi, expected", [
    ("better", 0.01, 0.2, "agrees"), ("better", -0.2, -0.01, "disagrees"), ("better", -0.05, 0.05, "disagrees"),
    ("better", -0.1, 0.3, "inconclusive"),
    ("no_gain", 0.01, 0.2, "disagrees"), ("no_gain", -0.3, 0.05, "agrees"), ("no_gain", -0.1, 0.3, "inconclusive"),
    ("matches", -0.05, 0.05, "agrees"), ("matches", 0.12, 0.3, "disagrees"), ("matches", -0.2, 0.05, "inconclusive"),
    ("not_worse", -0.05, 0.2, "agrees"), ("not_worse", -0.4, -0.15, "disagrees"),
    ("not_worse", -0.2, 0.0, "inconclusive"),
    ("drops", 0.05, 0.3, "agrees"), ("drops", -0.05, 0.05, "disagrees"), ("no_drop", -0.05, 0.05, "agrees"),
    ("no_drop", 0.2, 0.4, "disagrees"), ("no_drop", -0.4, -0.2, "agrees"), ("no_drop", -0.1, 0.3, "inconclusive"),
])
def test_verdict_rules(kind, lo, hi, expected):
    assert claims.verdict(kind, _result(lo, hi)) == expected


def test_a_time_to_threshold_neither_condition_reached_is_no_measurement():
    """Every seed of both never reaches the threshold: all count as the budget, a zero difference by
    construction, which must not decide "faster" (disagrees) or "no gain" (agrees)."""
    data = claims.Endpoints("goal", 1000.0, 0.5)
    for name in ("whole", "scratch"):
        data.values[name] = {seed: {"ttt": 1000.0} for seed in range(5)}
        data.reached[name] = {seed: False for seed in range(5)}
    result = claims.compare(data, "ttt", "whole", "scratch", paired=False, relative_margin=0.2)
    assert result.reached == {"whole": "0/5", "scratch": "0/5"}
    assert claims.verdict("better", result) == claims.verdict("no_gain", result) == "inconclusive"
    data.reached["scratch"][0] = True  # one seed reached near the budget's end: a measurement, if a poor one
    data.values["scratch"][0]["ttt"] = 990.0
    result = claims.compare(data, "ttt", "whole", "scratch", paired=False, relative_margin=0.2)
    assert claims.verdict("no_gain", result) == "agrees"


def test_a_time_to_threshold_from_above_the_threshold_is_not_testable(synthetic):
    """Whole-model transfer starts at 0.5 zero-shot in every seed, above the threshold (0.8 x scratch's late
    level, about 0.42): its time to threshold is its first window whatever it learns, so claim 4 (converges
    faster, task 2) is not judged on it; the jump start's claim 3 is."""
    root, study = synthetic
    results = study_report.claim_results(study, root / "results")
    data = study_report.load_task(study, root / "results", "goal").endpoints
    assert min(data.of("whole", "jump").values()) >= data.threshold
    assert results["4"].verdict == "not testable" and "starts at or above the threshold" in results["4"].missing
    assert results["4"].result is not None  # shown, with the reason
    data.values["whole"][0]["jump"] = 0.0  # one seed below: a measurement again
    assert claims.started_past_threshold(data, results["4"].claim) == ""


def test_the_margin_of_two_drops_is_relative_to_the_level_before_the_switch():
    """Two curricula compared on their drops: b's drop is near 0, so a margin relative to it would be 0 and
    "no gain" could only agree on a significant loss; relative to b's level before the switch it is not."""
    data = claims.Endpoints("mass", 1000.0, None)
    for name, drops in (("three_stage", [0.03, 0.01, 0.02, 0.025, 0.015]), ("two_stage_400", [0.0, 0.004, -0.002, 0.001, 0.003])):
        data.values[name] = {seed: {"drop": drop} for seed, drop in enumerate(drops)}
        data.switches[name] = {seed: [{"switch": 130, "before": 0.5, "drop": drop}] for seed, drop in enumerate(drops)}
    before = {seed: rows[-1]["before"] for seed, rows in data.switches["two_stage_400"].items()}
    result = claims.compare(data, "drop", "three_stage", "two_stage_400", paired=True, relative_margin=0.2,
                            seeds_before=before)
    assert result.reference == pytest.approx(0.5) and result.margin == pytest.approx(0.1)
    assert claims.verdict("no_gain", result) == "agrees"


def test_fine_tuned_seeds_are_paired_only_where_they_loaded_one_source_agent():
    """Seed k of whole and of policy fine-tune one source agent, and are paired; where a source was trained
    again between them (a fresh clone retrains sources) or a run did not record which, they are not."""
    data = claims.Endpoints("goal", 1000.0, None)
    for name, shift in (("whole", 0.0), ("policy", 0.05)):
        data.values[name] = {seed: {"late": 0.1 * seed + shift} for seed in range(4)}
        data.sources[name] = {seed: f"agent{seed}" for seed in range(4)}
    assert claims.compare(data, "late", "policy", "whole", paired=True, relative_margin=0.2).comparison.test == "paired"
    data.sources["policy"][2] = "agent2-trained-again"
    assert claims.compare(data, "late", "policy", "whole", paired=True, relative_margin=0.2).comparison.test == "Welch"
    data.sources["policy"][2] = None  # an export from before fingerprints were recorded
    assert claims.compare(data, "late", "policy", "whole", paired=True, relative_margin=0.2).comparison.test == "Welch"


def test_a_run_without_a_switch_has_no_drop():
    """A condition that never switched has no drop to judge; a drop of 0 would make "no drop" agree."""
    steps = np.arange(1, 101) * 100.0
    run = analyze.Run(Path("scratch"), "scratch", 0, steps, np.full(100, 0.5), np.zeros(100), steps)
    settings = yaml.safe_load(SMALL.read_text())["report"]
    endpoints = claims.run_endpoints(run, settings, 10_000.0)
    assert "late" in endpoints and "drop" not in endpoints and "first_drop" not in endpoints
    data = claims.Endpoints("mass", 10_000.0, None, {"scratch": {0: endpoints, 1: endpoints}})
    assert claims.compare(data, "drop", "scratch", None, paired=False, relative_margin=0.2) is None


def test_every_claim_names_conditions_of_the_small_study():
    study = load_study(SMALL)
    for claim in claims.paper_claims():
        assert claim.kind in claims.RULES and claim.endpoint in claims.ENDPOINT_LABELS, claim.number
        for name in (claim.a, claim.b, *(n for _, a, b in claim.secondary for n in (a, b))):
            if name is None:
                continue
            cond = study.conditions[name]
            assert cond.tasks is None or claim.task in cond.tasks, (claim.number, name)
    assert len({c.number for c in claims.paper_claims()}) == len(claims.paper_claims())


def test_report_rows_and_figures(synthetic, tmp_path):
    root, study = synthetic
    (tmp_path / "images").mkdir()
    for stale in ("study_size_across.png", "study_paper_goal_best.png"):  # an earlier report's; another study's
        (tmp_path / "images" / stale).write_bytes(b"png")
    path = study_report.build_report(study, root / "results", tmp_path)
    assert not (tmp_path / "images" / "study_size_across.png").exists()  # no longer drawn: removed
    assert (tmp_path / "images" / "study_paper_goal_best.png").exists()  # not this report's: kept
    text = path.read_text()
    assert "Left out, trained to another budget: scratch/seed=5 (25,000 env steps)." in text
    rows = [line for line in text.splitlines() if line.startswith("| ") and line.split("|")[1].strip()[:2].isdigit()
            and line.split("|")[2].strip() in "123"]
    assert len(rows) == len(claims.paper_claims())
    assert sum("not run yet" in r for r in rows) == sum(c.task != "goal" for c in claims.paper_claims())
    assert "| two_stage_middle | 1 | 20 k |" in text  # the switch table
    row = next(line for line in text.splitlines() if line.startswith("| two_stage_middle | 1 |"))
    assert "(none of the 5 seeds that dropped recovered)" in row  # 0.6 to 0.1, back to 0.6 only at the end
    for kind in ("finetune", "across", "curriculum", "best", "evaluation"):
        assert f"images/study_goal_{kind}.png" in text and (tmp_path / "images" / f"study_goal_{kind}.png").is_file()
    mtimes = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*") if p.is_file()}
    study_report.build_report(study, root / "results", tmp_path)  # unchanged results: nothing rewritten
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*") if p.is_file()} == mtimes


def test_report_without_results_says_not_run_yet(tmp_path):
    study = load_study(SMALL)
    text = study_report.build_report(study, tmp_path / "nothing", tmp_path / "docs").read_text()
    assert (f"0 agree, 0 disagree, 0 inconclusive at this scale, 0 not testable as designed, {len(claims.paper_claims())} "
            "not run yet") in text


def test_a_late_window_before_a_switch_fails_the_study_file(tmp_path):
    raw = yaml.safe_load(SMALL.read_text())
    raw["report"]["late_from"] = 0.5  # two_stage_late switches at 0.6
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ValueError, match="late_from.*two_stage_late"):
        load_study(path)


def test_the_report_says_when_the_endpoints_were_registered(synthetic, tmp_path):
    root, study = synthetic
    text = study_report.build_report(study, root / "results", tmp_path).read_text()
    assert f"- Registered: {study.report['registered']}" in text and "b707795" in study.report["registered"]
    raw = yaml.safe_load(SMALL.read_text())
    raw["report"]["registered"] = 2026
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ValueError, match="report: registered.*2026"):
        load_study(path)


def test_a_gain_over_a_reference_that_rounds_to_zero_gets_no_share():
    from trifinger_mj.study.report import result_text

    zero_shot = stats.welch([0.4, 0.5, 0.3], [0.0, 1e-6, 0.0])  # an untrained agent's jump start: about 0
    _, effect, _, _ = result_text(claims.Result("jump", "whole", "scratch", zero_shot, 0.0, 1e-6 / 3))
    assert effect.startswith("+0.400 [") and "%" not in effect, effect
    late = stats.welch([0.4, 0.5, 0.3], [0.1, 0.2, 0.3])
    _, effect, _, _ = result_text(claims.Result("late", "whole", "scratch", late, 0.04, 0.2))
    assert "(+100 %)" in effect, effect


def test_the_claims_file_reads_as_the_claims(tmp_path):
    paper = claims.paper_claims()
    assert len(paper) == 51 and paper[0] == claims.Claim("1", "size", "5.1.1", "Whole-model transfer gives a jump start "
                                                         "on task 1.", "better", "jump", "whole", "scratch",
                                                         (("late", "whole", "scratch"),))
    assert claims.load_claims(claims.PAPER_CLAIMS) == list(paper)


@pytest.mark.parametrize("entry, message", [
    ("{number: '1', task: size, section: '5', text: t, kind: better, endpoint: jump, a: x, b: y, colour: red}",
     "claim 1: unknown key(s) colour"),
    ("{number: '1', task: size, section: '5', text: t, kind: best, endpoint: jump, a: x, b: y}",
     "claim 1: kind='best' is unknown"),
    ("{number: '1', task: size, section: '5', text: t, kind: better, endpoint: speed, a: x, b: y}",
     "claim 1: endpoint 'speed' is unknown"),
    ("{number: '1', task: size, section: '5', text: t, kind: better, a: x, b: y}", "claim 1: missing endpoint"),
    ("{number: '1', task: size, section: '5', text: t, kind: better, endpoint: jump, a: x, b: y, a: z}",
     "duplicate key 'a'"),
])
def test_a_bad_claim_is_named_with_what_is_wrong(tmp_path, entry, message):
    path = tmp_path / "claims.yaml"
    path.write_text(f"claims:\n  - {entry}\n")
    with pytest.raises(ValueError, match=re.escape(message)):
        claims.load_claims(path)
    twice = tmp_path / "twice.yaml"
    good = "{number: '1', task: size, section: '5', text: t, kind: better, endpoint: jump, a: x, b: y}"
    twice.write_text(f"claims:\n  - {good}\n  - {good}\n")
    with pytest.raises(ValueError, match="the number '1' is given twice"):
        claims.load_claims(twice)
