# @package _global_
# The best configuration found so far: the last step of the ablation (conf/ablation/, which
# states each change once; docs/results.md has the runs that led here), without its
# ablation metadata. In short: goal-relative normalised state with range sensing of the 2
# nearest obstacles and fine goal features, a minimum-time shaped reward with log-progress
# terms that ends on reaching the pose (0.01 m, 0.5 deg), exploring starts for training
# episodes, TD3, a longer horizon and faster target updates, 150k env steps with a greedy
# evaluation every 5k, 800-step episodes, reporting the best evaluated policy. Network,
# batch, buffer and wheel limit are the paper's.
#   python -m omniexp.run experiment=best
#   python -m omniexp.run -m experiment=best hydra/launcher=population seed=range(0,10)
defaults:
  - /ablation@_global_: a11_long_episodes
  - _self_
ablation: null
