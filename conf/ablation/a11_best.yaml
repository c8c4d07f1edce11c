# @package _global_
# Ablation step 11: exactly experiment=best, whatever conf/experiment/best.yaml holds now
# (tests/test_report_ablation.py checks it): step 10 with TD3's own actor learning rate,
# 3e-4 instead of 1e-3 (on layout 104 the 1e-3 policy reached the pose region at 45k and
# then drifted off for good; docs/results.md).
defaults:
  - /experiment@_global_: best
  - _self_
ablation:
  step: 11
  name: a11_best
  change: agent.actor_lr=3e-4 (= experiment=best)
