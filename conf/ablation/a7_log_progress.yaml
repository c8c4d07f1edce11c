# @package _global_
# Ablation step 7 = step 6 + log-progress shaping: halving the position or orientation error
# pays the same at every scale, so the last centimetres and degrees are worth learning.
defaults:
  - a6_td3
  - _self_
ablation:
  step: 7
  name: a7_log_progress
reward:
  k_logd: 2.0
  k_logtheta: 1.0
