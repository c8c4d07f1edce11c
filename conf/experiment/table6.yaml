# @package _global_
# Table 6: orientation error of the proposed method for target orientations 30, 60, ..., 300 deg
# (the target position stays (8, 7.2)), 5 seeds each (50 jobs).
#   python -m omniexp.run -m experiment=table6
#   python -m omniexp.report multirun/<date>/<time> --format paper
# Job folders: env.target.2=<deg>,experiment=table6/seed=<seed>.
defaults:
  - override /method: paper_proposed
hydra:
  sweeper:
    params:
      env.target.2: range(30,301,30)   # target theta [deg], the third entry of env.target
      seed: range(0,5)
