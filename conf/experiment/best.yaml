# @package _global_
# The best configuration found so far (docs/results.md has the ablation that led here):
# goal-relative normalised state with range sensing of the 2 nearest obstacles and fine
# goal features, a minimum-time shaped reward with log-progress terms that ends on reaching
# the pose (0.01 m, 0.5 deg),
# exploring starts for training episodes, TD3, a longer horizon and faster target updates,
# 150k env steps with a greedy evaluation every 5k, 800-step episodes, reporting the best
# evaluated policy.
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
  fine_position_scale: 0.2        # m: tanh(offset / 0.2) features for the last centimetres
  fine_orientation_scale_deg: 10  # deg: tanh(dtheta / 10 deg)
reward:
  k_logd: 2.0                     # log-progress shaping: halving an error pays the same
  k_logtheta: 1.0                 # at every scale
env:
  random_start_prob: 0.5
  max_episode_steps: 800          # 500 cut off layout 115's long detour while it was learned
agent:
  gamma: 0.99
  tau: 0.005
  actor_lr: 1.0e-3
trainer:
  total_steps: 150000             # layout 101 first reached the pose at 135k (docs/results.md)
  eval_interval: 5000
  final_policy: best              # report the best greedy evaluation's policy (last_*: the last)
