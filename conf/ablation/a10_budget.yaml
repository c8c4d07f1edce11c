# @package _global_
# Ablation step 10 = step 9 on a longer budget with denser evaluations: 150k env steps, one
# greedy evaluation every 5k instead of 10k (layout 101 first reached the pose at 135k).
defaults:
  - a9_select_best
  - _self_
ablation:
  step: 10
  name: a10_budget
trainer:
  total_steps: 150000
  eval_interval: 5000
