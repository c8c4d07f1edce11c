# @package _global_
# Ablation step 6 = step 5 + TD3 with a faster actor.
defaults:
  - a5_exploring_starts
  - override /agent: td3
  - _self_
ablation:
  step: 6
  name: a6_td3
agent:
  actor_lr: 1.0e-3
