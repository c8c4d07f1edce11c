# @package _global_
# Ablation step 1 = step 0 + observations scaled to [-1, 1].
defaults:
  - a0_paper
  - _self_
ablation:
  step: 1
  name: a1_normalize
state:
  normalize: true
