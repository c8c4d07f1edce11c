# @package _global_
# Table 5: final position error of the previous vs the proposed method, 10 seeds each (20 jobs)
# on the paper's world and obstacle layout (env.obstacles.layout_seed fixed).
#   python -m omniexp.run -m experiment=table5
#   python -m omniexp.report multirun/<date>/<time> --format paper
# Job folders: experiment=table5,method=<method>/seed=<seed>.
hydra:
  sweeper:
    params:
      method: paper_previous,paper_proposed
      seed: range(0,10)
