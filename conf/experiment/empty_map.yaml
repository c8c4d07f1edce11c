# @package _global_
# The proposed method on the paper's map without obstacles: the easy case learning tests and
# quick comparisons use (no collisions, so the error reflects control alone).
#   python -m omniexp.run experiment=empty_map
defaults:
  - override /method: paper_proposed
  - override /env: empty
