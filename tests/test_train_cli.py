"""The Hydra entry point: every config option composes, bad configs fail early, runs and sweeps land where
documented, and the joblib and submitit launchers work on this machine."""

import dataclasses
import itertools
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import CONF, TINY, assert_config_error, composed, run_cli

pytestmark = pytest.mark.system

TASKS = sorted(p.stem for p in (CONF / "task").glob("*.yaml"))
CURRICULA = sorted(p.stem for p in (CONF / "curriculum").glob("*.yaml"))
AGENTS = sorted(p.stem for p in (CONF / "agent").glob("*.yaml"))
EXPERIMENTS = sorted(str(p.relative_to(CONF / "experiment").with_suffix("")) for p in (CONF / "experiment").rglob("*.yaml"))


def test_option_lists_are_complete():
    assert TASKS == ["fixed", "fixed_quick", "goal", "grasp", "mass", "size"]
    assert CURRICULA == ["adaptive", "none", "three_stage", "two_stage"]
    assert AGENTS == ["causalworld", "cpu_fast"]


@pytest.mark.parametrize("task, curriculum, agent", list(itertools.product(TASKS, CURRICULA, AGENTS)))
def test_every_combination_composes(task, curriculum, agent):
    config = composed([f"task={task}", f"curriculum={curriculum}", f"agent={agent}"])
    assert config.task.name == task and config.curriculum.name == curriculum
    assert set(config.curriculum.stages) <= set(config.task.stages)


@pytest.mark.parametrize("transfer", ["whole", "policy"])
def test_transfer_modes_compose(transfer):
    config = composed([f"transfer={transfer}", "transfer.source=runs/somewhere"])
    assert config.transfer.mode == transfer and config.transfer.source == "runs/somewhere"


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_experiments_compose(experiment):
    overrides = [f"+experiment={experiment}"]
    if "finetune" in experiment or "across" in experiment:
        overrides.append("transfer.source=runs/somewhere")
    composed(overrides)


def test_agent_yaml_matches_the_python_presets():
    from trifinger_mj.agent import PRESETS

    for name in AGENTS:
        assert composed([f"agent={name}"]).agent == PRESETS[name], name


def test_task_stages_follow_table1():
    size = composed(["task=size"]).task
    assert size.stages == {"preliminary": "paper_fixed", "intermediate": "size_intermediate", "advanced": "size_advanced"}
    assert composed(["task=goal"]).task.ood == "goal_ood"
    assert composed(["task=mass"]).task.env["observe_context"] == []  # mass is hidden
    assert composed(["task=grasp"]).task.env["task"] == "grasp"


def test_small_presets_keep_each_tasks_stages():
    # The quickstart trains on jittered starts; that must not leak into presets for other tasks.
    assert composed(["+experiment=quickstart"]).task.stages["advanced"] == "paper_fixed_jitter"
    assert composed(["+experiment=small/baseline", "task=size"]).task.stages["advanced"] == "size_advanced"
    finetune = composed(["+experiment=small/finetune", "transfer.source=runs/somewhere"])
    assert finetune.task.stages["advanced"] == "goal_advanced" and finetune.task.env["episode_seconds"] == 5.0
    assert composed(["+experiment=small/pretrain_grasp"]).task.stages["advanced"] == "paper_fixed"


def test_the_default_run_is_the_quickstart_set_up_on_a_quarter_of_its_budget():
    default, quick = composed([]), composed(["+experiment=quickstart"])
    assert dict(default.task.env) == dict(quick.task.env) and dict(default.task.stages) == dict(quick.task.stages)
    assert default.agent == quick.agent and default.eval.initial_joint_noise == quick.eval.initial_joint_noise == 0.02
    assert (default.total_steps, quick.total_steps) == (200_000, 800_000)


def test_quickstart_is_the_causalworld_actions_preset_plus_the_rate_limit_and_lr_schedule():
    base, quick = composed(["+experiment=quickstart_causalworld_actions"]), composed(["+experiment=quickstart"])
    assert base.task.env["max_target_step"] is None and quick.task.env["max_target_step"] == 0.03
    assert {**quick.task.env, "max_target_step": None} == dict(base.task.env)
    assert (base.agent.lr, base.agent.lr_final) == (3e-4, None)
    assert (quick.agent.lr, quick.agent.lr_final) == (1e-3, 1e-4)
    assert dataclasses.replace(quick.agent, lr=3e-4, lr_final=None) == base.agent
    assert (quick.task.stages, quick.total_steps, quick.eval) == (base.task.stages, base.total_steps, base.eval)
    # The fine-tuning targets keep CausalWorld's interface, so their pre-training does too.
    assert composed(["+experiment=small/pretrain_fixed"]).task.env["max_target_step"] is None


@pytest.mark.parametrize("overrides, message", [
    (["curriculum=two_stage", "curriculum.switch_at=[5000]", "total_steps=1000"], "reaches past the budget"),
    (["curriculum=three_stage", "curriculum.switch_at=[800,400]"], "strictly increasing"),
    (["transfer=whole"], "needs transfer.source"),
    (["agent.lr=-1"], "SACConfig.lr=-1"),
    (["eval.initial_joint_noise=nan"], "eval.initial_joint_noise=nan must be a finite number"),
    (["eval.every=nan"], "eval.every=nan must be a non-negative integer"),
    (["eval.episodes=2.5"], "eval.episodes=2.5 must be a positive integer"),  # crashed after 2,000 steps
    (["total_steps=abc"], "total_steps='abc' must be an integer number of env steps"),
    (["total_steps=1.5"], "total_steps=1.5 must be an integer number of env steps"),
    (["task.env.episode_seconds=nan"], "task.env.episode_seconds=nan must be a finite number of seconds"),
    (["task.env.skip_frame=true"], "task.env.skip_frame=True must be a positive integer"),
    (["task.env.intervention_space=A"], "outside the allowed range"),
    (["curriculum=two_stage", "curriculum.switch_at=[nan]"], "curriculum.switch_at=[nan] must be null or a list of"),
    (["transfer=whole", "transfer.source={tmp}/nowhere"], "transfer.source='{tmp}/nowhere' does not exist"),
    (["transfer=policy", "transfer.source={tmp}/notes.pt"], "transfer.source='{tmp}/notes.pt' is not a checkpoint"),
    (["transfer=policy", "transfer.source={tmp}"], "is a directory without checkpoints/final.pt"),
])
def test_bad_config_fails_before_training(tmp_path, overrides, message):
    (tmp_path / "notes.pt").write_text("not a checkpoint")
    overrides = [o.format(tmp=tmp_path) for o in overrides]
    result = run_cli([*overrides, f"out_dir={tmp_path}/runs"], tmp_path, check=False)
    assert_config_error(result, message.format(tmp=tmp_path))
    assert not (tmp_path / "runs").exists()  # checked before Hydra makes the run folder


def test_bad_sweep_fails_before_any_job(tmp_path):
    result = run_cli(["-m", "seed=0,1", "eval.episodes=2.5", f"out_dir={tmp_path}/runs"], tmp_path, check=False)
    assert_config_error(result, "eval.episodes=2.5 must be a positive integer")
    assert "(job seed=0)" in result.stderr and not (tmp_path / "runs").exists()
    result = run_cli(["-m", "seed=0,-1", *TINY, f"out_dir={tmp_path}/runs"], tmp_path, check=False)
    assert_config_error(result, "(job seed=-1): seed=-1 must be a non-negative integer")
    assert not (tmp_path / "runs").exists()  # seed=0 was not trained either


def test_a_job_that_fails_its_check_removes_the_folder_hydra_made(tmp_path):
    # Without the callback the job itself checks, after Hydra has made its folder: main removes it.
    result = run_cli(["~hydra.callbacks.check_config", "eval.episodes=2.5", f"out_dir={tmp_path}/runs"], tmp_path,
                     check=False)
    assert_config_error(result, "eval.episodes=2.5")
    assert not any((tmp_path / "runs").iterdir())


def test_bad_config_rerun_leaves_an_existing_run_alone(tmp_path):
    run_cli([*TINY, "task=goal", f"out_dir={tmp_path}"], tmp_path)
    run = next(tmp_path.rglob("summary.json")).parent

    def snapshot():
        return {p.relative_to(run): p.read_bytes() for p in sorted(run.rglob("*")) if p.is_file() and p.name != "train.log"}

    before = snapshot()
    # log_every stays out of folder names, so this lands on the finished run's folder.
    result = run_cli([*TINY, "task=goal", "log_every=0", f"out_dir={tmp_path}"], tmp_path, check=False)
    assert_config_error(result, "log_every=0 must be a positive integer")
    assert snapshot() == before  # its .hydra/config.yaml too
    result = run_cli(["~hydra.callbacks.check_config", *TINY, "task=goal", "log_every=0", f"out_dir={tmp_path}"],
                     tmp_path, check=False)
    assert_config_error(result, "log_every=0")
    assert (run / "checkpoints" / "final.pt").exists() and (run / "summary.json").exists()


def test_run_lands_in_a_named_folder_and_rerun_is_a_no_op(tmp_path):
    run_cli([*TINY, "task=goal", f"out_dir={tmp_path}"], tmp_path)
    runs = [p.parent for p in tmp_path.rglob("summary.json")]
    assert len(runs) == 1 and runs[0].name == "seed=0" and "task=goal" in runs[0].parent.name
    assert (runs[0] / "checkpoints" / "final.pt").exists() and (runs[0] / ".hydra" / "config.yaml").exists()
    again = run_cli([*TINY, "task=goal", f"out_dir={tmp_path}"], tmp_path)
    assert "already finished" in again.stdout


def test_policy_transfer_from_a_cli_run(tmp_path):
    # The preset's 20 k critic-only updates cut to 100: what is tested is the CLI's transfer, not their number.
    policy = ["transfer=policy", "transfer.critic_pretrain=100"]
    run_cli([*TINY, f"out_dir={tmp_path}/source"], tmp_path)
    source = next(Path(tmp_path, "source").rglob("final.pt")).parents[1]
    # A source that does not fit this run (another observation size) fails before a folder is made.
    misfit = run_cli([*TINY, "task.env.observe_context=[block_mass]", *policy, f"transfer.source='{source}'",
                      f"out_dir={tmp_path}/target"], tmp_path, check=False)
    assert_config_error(misfit, "does not fit this run")
    assert not Path(tmp_path, "target").exists()
    # Quoted: run folders hold '=' (seed=0), which Hydra's override grammar reads as syntax otherwise.
    run_cli([*TINY, "task=size", *policy, f"transfer.source='{source}'", f"out_dir={tmp_path}/target"], tmp_path)
    runs = [p.parent for p in Path(tmp_path, "target").rglob("summary.json")]
    assert len(runs) == 1
    other = source / "checkpoints" / "final.pt"  # another source: another folder, not "already finished"
    again = run_cli([*TINY, "task=size", *policy, f"transfer.source='{other}'", f"out_dir={tmp_path}/target"],
                    tmp_path)
    assert "already finished" not in again.stdout
    assert len(list(Path(tmp_path, "target").rglob("summary.json"))) == 2


def test_folder_names_tag_the_transfer_source():
    from trifinger_mj.train import run_dirname

    assert run_dirname("task=goal") == "task=goal" and run_dirname("") == "defaults"
    grasp = run_dirname("+experiment=small/finetune,task=goal", "runs/+experiment=small_pretrain_grasp/seed=0")
    fixed = run_dirname("+experiment=small/finetune,task=goal", "runs/+experiment=small_pretrain_fixed/seed=0")
    assert grasp.startswith("+experiment=small_finetune,task=goal,from=experiment_small_pretrain_grasp-")
    assert fixed != grasp and "/" not in fixed
    best = run_dirname("task=goal", "runs/+experiment=small_pretrain_fixed/seed=0/checkpoints/best.pt")
    assert best.startswith("task=goal,from=experiment_small_pretrain_fixed-")
    relative = "runs/+experiment=small_pretrain_fixed/seed=0"
    assert run_dirname("task=goal", relative) == run_dirname("task=goal", str(Path(relative).resolve()) + "/")
    assert run_dirname("task=goal", relative) == run_dirname("task=goal", relative.replace("seed=0", "seed=1"))
    long_a, long_b = run_dirname("x=" + "a" * 300), run_dirname("x=" + "a" * 299 + "b")
    assert len(long_a) == 200 and long_a != long_b


def test_joblib_multirun_two_jobs(tmp_path):
    run_cli(["-m", "hydra/launcher=local", "hydra.launcher.n_jobs=2", "seed=0,1", *TINY, f"out_dir={tmp_path}"], tmp_path)
    runs = sorted(p.parent for p in tmp_path.rglob("summary.json"))
    assert [p.name for p in runs] == ["seed=0", "seed=1"]
    assert runs[0].parent == runs[1].parent  # one folder per condition, a folder per seed


def test_submitit_local_launcher(tmp_path):
    run_cli(["-m", "hydra/launcher=slurm_local", "seed=3", *TINY, f"out_dir={tmp_path}"], tmp_path)
    assert [p.parent.name for p in tmp_path.rglob("summary.json")] == ["seed=3"]


def test_train_help_says_what_it_does_and_shows_the_presets(tmp_path):
    result = run_cli(["--help"], tmp_path)
    text = result.stdout
    assert text.startswith("python -m trifinger_mj.train") and "Trains a SAC agent" in text
    for shown in ("+experiment=quickstart", "+experiment=small/", "+experiment=paper/", "population=K",
                  "seeds seed .. seed+K-1", "docs/training.md", "task: fixed, fixed_quick, goal, grasp, mass, size",
                  "experiment/small: baseline", "eval.initial_joint_noise", "--cfg job"):
        assert shown in text, shown
    assert "(now 0.0)" in run_cli(["--help", "task=size"], tmp_path).stdout  # composed values, with overrides
    assert "powered by Hydra" not in text


def test_bench_help_lists_the_benchmarks():
    result = subprocess.run([sys.executable, "-m", "trifinger_mj.bench", "--help"], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
    for name in ("env", "sac", "train"):
        assert any(line.split()[:1] == [name] for line in result.stdout.splitlines()), name
    bare = subprocess.run([sys.executable, "-m", "trifinger_mj.bench"], capture_output=True, text=True, timeout=60)
    assert bare.returncode == 2 and "benchmarks:" in bare.stderr
