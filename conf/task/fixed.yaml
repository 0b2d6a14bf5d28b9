# @package _global_
# The paper's preliminary task (Table 1, first column): every variable fixed.
# Global package: a task sets its evaluation start noise (eval.initial_joint_noise) beside its own keys.
task:
  name: fixed
  env:
    task: push
    reward: paper                 # Eqn 2; causalworld / causalworld_sac for CausalWorld's weights
    intervention_space: paper
    skip_frame: 10
    episode_seconds: 10.0
    max_target_step: null         # rad per env step; null is CausalWorld's interface (targets jump freely)
    observe_context: []           # e.g. [block_mass] for a context-aware run
  stages:
    preliminary: paper_fixed
    intermediate: paper_fixed
    advanced: paper_fixed
  ood: paper_fixed
eval:
  # Nothing random: evaluation episodes differ only by this start-pose noise (rad, uniform).
  initial_joint_noise: 0.02
