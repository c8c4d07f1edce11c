# @package _global_
# Ablation step 4 = step 3 + the goal-relative state with range sensing of the obstacles
# (still normalised).
defaults:
  - a3_shaped
  - override /state: goal_obstacles
  - _self_
ablation:
  step: 4
  name: a4_goal_obstacles
state:
  normalize: true
