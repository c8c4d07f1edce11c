# @package _global_
# Ablation step 2 = step 1 + a longer horizon and faster target updates.
defaults:
  - a1_normalize
  - _self_
ablation:
  step: 2
  name: a2_horizon
agent:
  gamma: 0.99
  tau: 0.005
