# @package _global_
# The best configuration found so far (docs/results.md has the ablation that led here):
# goal-relative normalised state with range sensing of the 2 nearest obstacles, a
# minimum-time shaped reward that ends on reaching the pose,
# exploring starts for training episodes, TD3, a longer horizon and faster target updates.
# Network, batch, buffer and wheel limit are the paper's.
#   python -m omniexp.run experiment=best
#   python -m omniexp.run -m experiment=best hydra/launcher=population seed=range(0,10)
defaults:
  - override /agent: td3
  - override /state: goal_obstacles
  - override /reward: shaped
  - override /termination: pose_reached
state:
  normalize: true
env:
  random_start_prob: 0.5
agent:
  gamma: 0.99
  tau: 0.005
  actor_lr: 1.0e-3
trainer:
  total_steps: 100000
  eval_interval: 10000
