# @package _global_
# experiment=best trained for the protocol's question on the paper's map: does the policy
# reach the paper's target from any free start? Every training episode starts from a random
# free pose (best: half of them) and the replay buffer holds 100k transitions (best: 10k).
# The two changes were measured together (docs/results.md, "Under the evaluation protocol").
#   python -m omniexp.run experiment=paper_map_any_start
defaults:
  - best
  - _self_
env:
  random_start_prob: 1.0
agent:
  buffer_size: 100000
