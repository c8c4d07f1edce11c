# @package _global_
# Ablation step 11 = step 10 with 800- instead of 500-step episodes (training and greedy
# evaluation); experiment=best is this step without the ablation metadata. The 500-step
# limit cut off the long detour around layout 115's obstacles while it was being learned
# (the reference controller needs 390 steps there).
defaults:
  - a10_budget
  - _self_
ablation:
  step: 11
  name: a11_long_episodes
env:
  max_episode_steps: 800
