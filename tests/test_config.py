"""The run config's rule tables: every setting refuses a value of the wrong type (a bool or float where an
integer is meant, NaN or infinity where a finite number is), naming the setting, the value and what is
allowed; one name per knob; a transfer source is a checkpoint; and a bad config's folder is removed only if
Hydra has only just made it."""

import dataclasses
import math

import pytest
import torch

from trifinger_mj.agent import SAC, SACConfig, save
from trifinger_mj.checks import InvalidValue
from trifinger_mj.config import TaskConfig, TrainConfig, config_from_dict, config_to_dict
from trifinger_mj.curriculum import CurriculumConfig
from trifinger_mj.env import TriFingerEnv
from trifinger_mj.evaluation import EvalConfig
from trifinger_mj.preflight import remove_new_job_dir
from trifinger_mj.transfer import TransferConfig, resolve_source

from helpers import composed

pytestmark = pytest.mark.unit


TASK = TaskConfig("fixed", env={"episode_seconds": 1.0}, stages={"advanced": "paper_fixed"})
NAN, INF = math.nan, math.inf


@pytest.mark.parametrize("make, message", [
    # TrainConfig
    (lambda: TrainConfig(TASK, total_steps="abc"), "total_steps='abc' must be an integer number of env steps"),
    (lambda: TrainConfig(TASK, total_steps=1.5), "total_steps=1.5 must be an integer"),
    (lambda: TrainConfig(TASK, total_steps=True), "total_steps=True must be an integer"),
    (lambda: TrainConfig(TASK, total_steps=0), "total_steps=0 must be positive"),
    (lambda: TrainConfig(TASK, seed=-1), "seed=-1 must be a non-negative integer"),
    (lambda: TrainConfig(TASK, seed=1.0), "seed=1.0 must be a non-negative integer"),
    (lambda: TrainConfig(TASK, checkpoint_every=NAN), "checkpoint_every=nan must be a positive integer"),
    (lambda: TrainConfig(TASK, log_every=0), "log_every=0 must be a positive integer"),
    (lambda: TrainConfig(TASK, torch_threads=2.0), "torch_threads=2.0 must be a positive integer"),
    (lambda: TrainConfig(TASK, save_replay=1), "save_replay=1 must be true or false"),
    (lambda: TrainConfig(TASK, quiet="no"), "quiet='no' must be true or false"),
    # EvalConfig
    (lambda: EvalConfig(every=NAN), "eval.every=nan must be a non-negative integer"),
    (lambda: EvalConfig(every=-1), "eval.every=-1 must be a non-negative integer"),
    (lambda: EvalConfig(episodes=2.5), "eval.episodes=2.5 must be a positive integer"),
    (lambda: EvalConfig(episodes=True), "eval.episodes=True must be a positive integer"),
    (lambda: EvalConfig(seed=-3), "eval.seed=-3 must be a non-negative integer"),
    (lambda: EvalConfig(initial_joint_noise=NAN), "eval.initial_joint_noise=nan must be a finite number"),
    (lambda: EvalConfig(initial_joint_noise=INF), "eval.initial_joint_noise=inf must be a finite number"),
    (lambda: EvalConfig(initial_joint_noise=-0.1), "eval.initial_joint_noise=-0.1 must be a finite number of rad, >= 0"),
    (lambda: EvalConfig(initial_joint_noise="0.1"), "eval.initial_joint_noise='0.1' must be"),
    # CurriculumConfig
    (lambda: CurriculumConfig(stages=("preliminary", "advanced"), switch_at=[NAN]),
     r"curriculum.switch_at=\[nan\] must be null or a list of integer env steps"),
    (lambda: CurriculumConfig(stages=("preliminary", "advanced"), switch_at=[1.5]), r"curriculum.switch_at=\[1.5\]"),
    (lambda: CurriculumConfig(stages=("preliminary", "advanced"), switch_at=100), "curriculum.switch_at=100"),
    (lambda: CurriculumConfig(stages="advanced"), "curriculum.stages='advanced' must be a list of stage names"),
    (lambda: CurriculumConfig(adaptive="yes"), "curriculum.adaptive='yes' must be true or false"),
    (lambda: CurriculumConfig(threshold=NAN), r"curriculum.threshold=nan must be in \(0, 1\]"),
    (lambda: CurriculumConfig(threshold="high"), "curriculum.threshold='high' must be a number"),
    (lambda: CurriculumConfig(window=2.5), "curriculum.window=2.5 must be a positive integer"),
    (lambda: CurriculumConfig(max_stage_steps=1e4), "curriculum.max_stage_steps=10000.0 must be null or"),
    # TransferConfig
    (lambda: TransferConfig(mode=1), r"transfer.mode=1 must be one of \['none', 'whole', 'policy'\]"),
    (lambda: TransferConfig(mode="whole", source=3), "transfer.source=3 must be null or a path"),
    (lambda: TransferConfig(warmup_with_policy="true"), "transfer.warmup_with_policy='true' must be true or false"),
    # TaskConfig, and its env arguments under their config names
    (lambda: TaskConfig("fixed", env={"episode_seconds": NAN}), "task.env.episode_seconds=nan must be a finite number"),
    (lambda: TaskConfig("fixed", env={"episode_seconds": "10"}), "task.env.episode_seconds='10' must be a finite"),
    (lambda: TaskConfig("fixed", env={"skip_frame": 2.0}), "task.env.skip_frame=2.0 must be a positive integer"),
    (lambda: TaskConfig("fixed", env={"max_target_step": NAN}), "task.env.max_target_step=nan must be positive"),
    (lambda: TaskConfig("fixed", env={"observe_context": "block_mass"}), "task.env.observe_context='block_mass' must be a list"),
    (lambda: TaskConfig("fixed", env={"tie_goal_size": 0}), "task.env.tie_goal_size=0 must be True or False"),
    (lambda: TaskConfig("fixed", env={"skip_frames": 3}), r"task.env: unknown \['skip_frames'\]; allowed: \['task'"),
    (lambda: TaskConfig("fixed", env={"reward": "bogus"}), "task fixed: unknown push reward 'bogus'"),
    (lambda: TaskConfig("fixed", stages={"advanced": 3}), "task.stages=.* must be a mapping of stage name -> distribution"),
    (lambda: TaskConfig("fixed", ood=1), "task.ood=1 must be null or a distribution name"),
])
def test_rule_tables_name_the_setting_and_what_is_allowed(make, message):
    with pytest.raises(ValueError, match=message):
        make()


@pytest.mark.parametrize("kwargs, message", [
    (dict(skip_frame=True), "skip_frame must be a positive integer .*, got True"),
    (dict(skip_frame=0), "skip_frame must be a positive integer .*, got 0"),
    (dict(episode_seconds=NAN), "episode_seconds must be a finite number of seconds, got nan"),
    (dict(episode_seconds=INF), "episode_seconds must be a finite number of seconds, got inf"),
    (dict(episode_seconds=-1.0), "episode_seconds must be positive, got -1.0"),
    (dict(episode_seconds=0.01), r"episode_seconds must be at least one env step \(0.04 s at skip_frame=10\), got 0.01"),
    (dict(max_target_step=INF), "max_target_step must be positive .* and finite, or None, got inf"),
    (dict(observe_context="block_mass"), "observe_context must be a list of names from"),
    (dict(width=0), r"width must be a positive integer \(pixels\), got 0"),
    (dict(height=64.0), r"height must be a positive integer \(pixels\), got 64.0"),
    (dict(render_mode="human"), "render_mode must be None or 'rgb_array', got 'human'"),
])
def test_env_arguments_are_checked_first(kwargs, message):
    with pytest.raises(InvalidValue, match=message):
        TriFingerEnv(**kwargs)


def test_valid_values_pass():
    TrainConfig(TASK, seed=0, total_steps=1, save_replay=True)
    EvalConfig(every=0, episodes=1, seed=0, initial_joint_noise=0)  # an int noise is a number
    CurriculumConfig(stages=["preliminary", "advanced"], switch_at=[100], max_stage_steps=None)
    assert CurriculumConfig(stages=["preliminary", "advanced"], switch_at=[100]).switch_at == (100,)
    TaskConfig("fixed", env={"episode_seconds": 5, "max_target_step": 0.03, "observe_context": ["block_mass"]})


@pytest.mark.parametrize("task, noise", [("fixed", 0.02), ("grasp", 0.02), ("size", 0.0), ("goal", 0.0), ("mass", 0.0)])
def test_each_task_sets_eval_initial_joint_noise(task, noise):
    config = composed([f"task={task}"])
    assert config.eval.initial_joint_noise == noise and config.task.name == task
    # One name per knob: the command line's eval.initial_joint_noise wins over the task's value.
    assert composed([f"task={task}", "eval.initial_joint_noise=0.05"]).eval.initial_joint_noise == 0.05


def test_presets_keep_their_tasks_eval_noise():
    assert composed(["+experiment=quickstart"]).eval.initial_joint_noise == 0.02
    assert composed(["+experiment=small/baseline"]).eval.initial_joint_noise == 0.0  # task=goal
    assert composed(["+experiment=small/baseline", "task=fixed"]).eval.initial_joint_noise == 0.02


def test_a_record_with_the_old_task_eval_joint_noise_still_loads():
    # A composed config from before the rename (a checkpoint's extra["record"], a run's .hydra/config.yaml)
    # holds task.eval_joint_noise beside eval.initial_joint_noise; the typed config (extra["config"]) never did.
    record = config_to_dict(composed(["task=size"]))
    record["task"]["eval_joint_noise"] = 0.0
    assert config_from_dict(record) == composed(["task=size"])


def _checkpoint(path):
    env = TriFingerEnv(episode_seconds=1.0)
    agent = SAC.for_spaces(env.observation_space, env.action_space, SACConfig(hidden_sizes=(8,), batch_size=8,
                                                                              buffer_size=100, device="cpu"))
    save(path, agent)


def test_a_transfer_source_must_hold_a_checkpoint(tmp_path):
    with pytest.raises(ValueError, match="transfer.source='.*nowhere' does not exist"):
        resolve_source(tmp_path / "nowhere")
    (tmp_path / "run").mkdir()
    with pytest.raises(ValueError, match="is a directory without checkpoints/final.pt or checkpoints/latest.pt"):
        resolve_source(tmp_path / "run")
    (tmp_path / "notes.pt").write_text("not a checkpoint")
    with pytest.raises(ValueError, match="transfer.source='.*notes.pt' is not a checkpoint .*not a readable checkpoint"):
        resolve_source(tmp_path / "notes.pt")
    torch.save({"weights": torch.zeros(2)}, tmp_path / "foreign.pt")
    with pytest.raises(ValueError, match="foreign.pt' is not a checkpoint .*no 'format'"):
        resolve_source(tmp_path / "foreign.pt")
    (tmp_path / "run" / "checkpoints").mkdir()
    _checkpoint(tmp_path / "run" / "checkpoints" / "latest.pt")
    assert resolve_source(tmp_path / "run") == tmp_path / "run" / "checkpoints" / "latest.pt"
    assert resolve_source(tmp_path / "run" / "checkpoints" / "latest.pt").name == "latest.pt"
    # A config naming a source that is gone still builds (a finished run's config, read back by evaluate).
    assert TransferConfig("whole", str(tmp_path / "nowhere")).source.endswith("nowhere")


def _hydra_start(run_dir):
    """What Hydra writes into a job's folder before the job runs."""
    (run_dir / ".hydra").mkdir(parents=True)
    for name in ("config.yaml", "hydra.yaml", "overrides.yaml"):
        (run_dir / ".hydra" / name).write_text("{}\n")
    (run_dir / "train.log").write_text("")


def test_a_new_job_folder_is_removed_up_to_out_dir(tmp_path):
    out = tmp_path / "runs"
    new = out / "task=goal" / "seed=0"
    _hydra_start(new)
    remove_new_job_dir(new, out)
    assert out.is_dir() and not any(out.iterdir())


def test_a_folder_that_holds_a_run_or_a_sibling_is_kept(tmp_path):
    out = tmp_path / "runs"
    run = out / "task=goal" / "seed=0"
    _hydra_start(run)
    (run / "checkpoints").mkdir()
    (run / "checkpoints" / "latest.pt").write_bytes(b"x")
    remove_new_job_dir(run, out)
    assert (run / "checkpoints" / "latest.pt").exists() and (run / ".hydra" / "config.yaml").exists()
    (run / ".hydra" / "extra.yaml").write_text("")  # .hydra with something Hydra does not write: kept too
    (run / "checkpoints" / "latest.pt").unlink()
    (run / "checkpoints").rmdir()
    remove_new_job_dir(run, out)
    assert run.is_dir()
    sibling = out / "task=goal" / "seed=1"
    _hydra_start(sibling)
    remove_new_job_dir(sibling, out)
    assert not sibling.exists() and run.is_dir()  # the condition's folder stays: it holds seed=0


def test_configs_round_trip_with_the_checks():
    config = composed(["task=size", "curriculum=two_stage"])
    assert config_from_dict(config_to_dict(config)) == config
    assert dataclasses.replace(config.eval, episodes=3).episodes == 3


def test_stage_distributions_must_lie_in_the_tasks_space():
    task = TaskConfig("x", env={"intervention_space": "A"}, stages={"advanced": "paper_fixed"}, ood="paper_fixed")
    with pytest.raises(ValueError, match="task x: paper_fixed: .*outside the allowed range"):
        task.check_distributions(("advanced",))
    TaskConfig("x", env={"intervention_space": "paper"}, stages={"advanced": "paper_fixed"}).check_distributions(("advanced",))
