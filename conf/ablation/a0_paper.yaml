# @package _global_
# Ablation step 0: the paper's proposed method, exactly what experiment=paper_proposed sets,
# on the budget every step of the ablation uses (100k env steps, an evaluation every 10k).
# Each later step pulls the previous one and adds one change (docs/report.md):
#   python -m omniexp.run ablation=a0_paper
#   python -m omniexp.run -m 'ablation=glob(a*)' 'seed=range(0,10)' hydra/launcher=population hydra.sweep.dir=multirun/ablation
#   python -m omniexp.report multirun/ablation --format ablation
defaults:
  - /experiment@_global_: paper_proposed
  - _self_
ablation:
  step: 0
  name: a0_paper
trainer:
  total_steps: 100000
  eval_interval: 10000
