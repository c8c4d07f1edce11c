# @package _global_
# Ablation step 9: exactly experiment=best, whatever conf/experiment/best.yaml holds now
# (tests/test_report_ablation.py checks it). While best.yaml adds nothing to step 6 this row
# repeats step 6; when best.yaml changes, this row shows what the changes since step 6 bought.
defaults:
  - /experiment@_global_: best
  - _self_
ablation:
  step: 9
  name: a9_best
  change: the rest of experiment=best (conf/experiment/best.yaml)
