# @package _global_
# One run of the previous method [16] on the paper's world: Table 5's left column.
#   python -m omniexp.run experiment=paper_previous
defaults:
  - override /method: paper_previous
