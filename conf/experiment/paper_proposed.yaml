# @package _global_
# One run of the paper's proposed method on the paper's world (section 4.1, Tables 1-4).
#   python -m omniexp.run experiment=paper_proposed
defaults:
  - override /method: paper_proposed
