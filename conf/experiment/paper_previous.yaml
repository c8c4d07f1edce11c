# @package _global_
# One run of the previous method [16] on the paper's world: Table 5's left column.
#   python -m omniexp.run experiment=paper_previous
# An alias: the method's settings live in conf/method/paper_previous.yaml (their one source);
# tests/test_config.py checks that experiment=paper_previous composes what method= does.
defaults:
  - override /method: paper_previous
