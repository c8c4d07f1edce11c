# @package _global_
# Ablation step 9 = step 8 + trainer.final_policy=best: the same training as step 8,
# reporting the best greedy evaluation's policy instead of the last (SB3 EvalCallback).
defaults:
  - a8_fine_state
  - _self_
ablation:
  step: 9
  name: a9_select_best
trainer:
  final_policy: best
