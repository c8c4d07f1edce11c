# @package _global_
# Ablation step 11: exactly experiment=best, whatever conf/experiment/best.yaml holds now
# (tests/test_report_ablation.py checks it): step 10 with a 100k replay buffer instead of
# the paper's 10k (on layout 104 the 10k-buffer policy reached the pose region at 45k and
# then drifted off for good; docs/results.md).
defaults:
  - /experiment@_global_: best
  - _self_
ablation:
  step: 11
  name: a11_best
  change: agent.buffer_size=100000 (= experiment=best)
