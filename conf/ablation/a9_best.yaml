# @package _global_
# Ablation step 9: exactly experiment=best, whatever conf/experiment/best.yaml holds now
# (tests/test_report_ablation.py checks it): step 8 + trainer.final_policy=best, i.e. the
# same training as step 8, reporting the best greedy evaluation's policy instead of the last.
defaults:
  - /experiment@_global_: best
  - _self_
ablation:
  step: 9
  name: a9_best
  change: the rest of experiment=best (conf/experiment/best.yaml)
