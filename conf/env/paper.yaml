# The paper's world (section 4.1). Physical values the paper does not give are documented
# defaults: a Festo Robotino (R = 0.040 m, L = 0.125 m), dt = 0.1 s.
defaults:
  - base_env
  - _self_
dt: 0.1                        # s, one control step
width: 10.0                    # m
height: 10.0                   # m
start: [2.0, 2.0, 0.0]         # x [m], y [m], theta [deg]
target: [8.0, 7.2, 90.0]       # x [m], y [m], theta [deg]
d0: 0.5                        # m, target-region radius (Table 4)
max_episode_steps: 500         # truncation; the in-region bonus makes a step limit mandatory
random_start_prob: 0.0         # exploring starts: share of training episodes from a random pose
num_envs: 1                    # robots trained at once (a vector env); step counts are robot-steps
kinematics:
  variant: paper               # paper: Eq. 1 as printed (R/3); exact: pseudo-inverse (2R/3)
  wheel_radius: 0.040          # m, R
  body_radius: 0.125           # m, L (also the robot's collision radius)
  wheel_angles_deg: [0.0, 120.0, 240.0]
  wheel_limit: 15.707963267948966   # rad/s = 5 pi (Table 1)
obstacles:
  count: 4                     # section 4.1
  diameter_range: [1.5, 2.5]   # m, section 4.1
  layout_seed: 0               # separate from the training seed
  clearance: 0.5               # m of free space kept around start and target (beyond L)
  explicit: null               # or a list of [x, y, radius] to fix the layout by hand
task:                          # each episode's layout, start, target (omniexp/env/tasks.py)
  start: fixed                 # fixed: env.start | random: a free pose each episode
  target: fixed                # fixed: env.target | random: a free pose, min_target_distance away
  layout: fixed                # fixed: layout_seed | random: a new layout each episode
  min_target_distance: 1.0     # m between a random start or target and the other
  pose_margin: 0.2             # m a random pose keeps from walls and obstacles
  obstacle_curriculum_episodes: 0   # > 0: random layouts grow from 0 to all obstacles over N episodes
  distance_curriculum_episodes: 0   # > 0: start and target at most a bound apart, growing over N episodes
  curriculum_start_distance: 2.0    # m: that bound at the first training episode (to the diagonal at N)
  tight_fraction: 0.0          # share of training tasks with one end within tight_margin of an obstacle or edge
  tight_margin: 0.25           # m: that bound (> pose_margin)
