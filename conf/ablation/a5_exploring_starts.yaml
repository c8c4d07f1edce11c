# @package _global_
# Ablation step 5 = step 4 + exploring starts (training episodes only; evaluation always
# starts from env.start).
defaults:
  - a4_goal_obstacles
  - _self_
ablation:
  step: 5
  name: a5_exploring_starts
env:
  random_start_prob: 0.5
