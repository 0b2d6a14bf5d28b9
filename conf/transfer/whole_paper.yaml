# The paper's whole-model transfer, as SB3's load-then-learn does it: actor, critic (and target) and
# temperature from transfer.source; fresh Adam, an empty replay buffer, updates from agent.learning_starts on.
defaults:
  - none
  - _self_
name: whole_paper
mode: whole
zero_shot_episodes: 100     # the loaded agent before any update: the jump start
