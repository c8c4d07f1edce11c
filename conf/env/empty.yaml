# The paper's map without obstacles.
defaults:
  - paper
  - _self_
obstacles:
  count: 0
