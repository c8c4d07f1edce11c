# @package _global_
# Ablation step 10: exactly experiment=best, whatever conf/experiment/best.yaml holds now
# (tests/test_report_ablation.py checks it): step 9 on a longer budget with denser
# evaluations (150k env steps, one greedy evaluation every 5k instead of 10k).
defaults:
  - /experiment@_global_: best
  - _self_
ablation:
  step: 10
  name: a10_best
  change: trainer.total_steps=150000 trainer.eval_interval=5000 (= experiment=best)
