# @package _global_
# One run of the paper's proposed method on the paper's world (section 4.1, Tables 1-4).
#   python -m omniexp.run experiment=paper_proposed
# An alias: the method's settings live in conf/method/paper_proposed.yaml (their one source),
# which also composes with other experiments (experiment=table5 sweeps method=...);
# tests/test_config.py checks that experiment=paper_proposed composes what method= does.
defaults:
  - override /method: paper_proposed
