seed: 1
env:
  dt: 0.1
  width: 10.0
  height: 10.0
  start:
  - 2.0
  - 2.0
  - 0.0
  target:
  - 8.0
  - 7.2
  - 90.0
  d0: 0.5
  max_episode_steps: 500
  random_start_prob: 0.5
  num_envs: 1
  kinematics:
    variant: paper
    wheel_radius: 0.04
    body_radius: 0.125
    wheel_angles_deg:
    - 0.0
    - 120.0
    - 240.0
    wheel_limit: 15.707963267948966
  obstacles:
    count: 0
    diameter_range:
    - 1.5
    - 2.5
    layout_seed: 0
    clearance: 0.5
    explicit: null
  task:
    start: fixed
    target: fixed
    layout: fixed
    min_target_distance: 1.0
    pose_margin: 0.2
    obstacle_curriculum_episodes: 0
    distance_curriculum_episodes: 0
    curriculum_start_distance: 2.0
    tight_fraction: 0.0
    tight_margin: 0.25
  safety_filter:
    enabled: false
    margin: 0.02
    rate: 0.3
state:
  _target_: omniexp.env.states.GoalObstaclesState
  normalize: true
  fine_position_scale: 0.0
  fine_orientation_scale_deg: 0.0
  n_obstacles: 2
  sensing_range: 2.0
  sense_walls: false
  path_direction: false
  path_resolution: 0.1
  sense_ahead: false
action:
  _target_: omniexp.env.actions.WheelSpeeds
  power: 1.0
reward:
  scale: 1.0
  r1: -100.0
  r2: -100.0
  k_d: 10.0
  k_theta: 2.0
  k4: 0.05
  k5: 0.0
  k6: 0.05
  k_logd: 0.0
  k_logtheta: 0.0
  bonus: 100.0
  position_tol: 0.01
  orientation_tol_deg: 0.5
  terms:
    collision:
      _target_: omniexp.env.rewards.CollisionPenalty
      value: -100.0
    out_of_map:
      _target_: omniexp.env.rewards.OutOfMapPenalty
      value: -100.0
    progress:
      _target_: omniexp.env.shaping.PoseProgress
      k_d: 10.0
      k_theta: 2.0
      distance: euclidean
      resolution: 0.1
      crash_progress: true
      clearance: 0.0
    log_progress:
      _target_: omniexp.env.shaping.LogPoseProgress
      k_logd: 0.0
      k_logtheta: 0.0
    orientation:
      _target_: omniexp.env.rewards.OrientationPenalty
      k4: 0.05
    orientation_change:
      _target_: omniexp.env.rewards.OrientationChangePenalty
      k5: 0.0
    distance:
      _target_: omniexp.env.rewards.DistancePenalty
      k6: 0.05
    pose_reached:
      _target_: omniexp.env.shaping.PoseReachedBonus
      value: 100.0
      position_tol: 0.01
      orientation_tol_deg: 0.5
termination:
  rules:
    collision:
      _target_: omniexp.env.terminations.OnCollision
    out_of_map:
      _target_: omniexp.env.terminations.OnOutOfMap
    pose_reached:
      _target_: omniexp.env.terminations.PoseReached
      position_tol: 0.01
      orientation_tol_deg: 0.5
network:
  actor_hidden:
  - 32
  - 256
  - 32
  critic_hidden:
  - 32
  - 256
  - 32
  activation: tanh
  critic_layer_norm: false
agent:
  _target_: omniexp.agents.ddpg.TD3
  actor_lr: 0.001
  critic_lr: 0.001
  gamma: 0.99
  tau: 0.005
  target_update_interval: 1
  grad_clip: null
  backend: manual
  caps_temporal: 0.0
  caps_spatial: 0.0
  caps_sigma: 0.05
  preactivation_penalty: 0.0
  search_samples: 0
  search_states: 64
  search_margin: 1.0
  search_weight: 5.0
  batch_size: 64
  buffer_size: 10000
  learning_starts: 500
  n_step: 1
  noise:
    kind: gaussian
    sigma0: 0.5
    decay: 0.995
    decay_unit: episode
    sigma_min: 0.0
    theta: 0.15
  her:
    goals: 0
    strategy: future
    line_of_sight: false
  policy_noise: 0.2
  noise_clip: 0.5
  policy_delay: 2
trainer:
  total_steps: 50000
  updates_per_step: 1.0
  eval_interval: 10000
  checkpoint_interval: 10000
  log_interval: 250
  resume: false
  skip_done: true
  overwrite: false
  objective: final_position_error
  torch_threads: 1
  progress: false
  eval_images: true
  final_policy: last
  candidate_actors:
  - online
  eval_episodes: 20
  test_episodes: 100
  eval_seed: 1
  test_seed: 2
  goal_position_tol: 0.02
  goal_orientation_tol_deg: 1.0
ablation:
  step: 6
  name: a6_td3
