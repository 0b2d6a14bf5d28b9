# The paper's preliminary task (Table 1, first column): every variable fixed.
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
# Nothing random: evaluation episodes differ only by this start-pose noise (rad, uniform).
eval_joint_noise: 0.02
