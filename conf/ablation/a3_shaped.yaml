# @package _global_
# Ablation step 3 = step 2 + the shaped reward, ending the episode on reaching the pose.
defaults:
  - a2_horizon
  - override /reward: shaped
  - override /termination: pose_reached
  - _self_
ablation:
  step: 3
  name: a3_shaped
