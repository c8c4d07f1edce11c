seed: 0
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
  - 240.0
  d0: 0.5
  max_episode_steps: 800
  random_start_prob: 0.5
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
    count: 4
    diameter_range:
    - 1.5
    - 2.5
    layout_seed: 0
    clearance: 0.5
    explicit: null
state:
  _target_: omniexp.env.states.GoalObstaclesState
  normalize: true
  fine_position_scale: 0.2
  fine_orientation_scale_deg: 10.0
  n_obstacles: 2
  sensing_range: 2.0
action:
  _target_: omniexp.env.actions.WheelSpeeds
reward:
  scale: 1.0
  r1: -100.0
  r2: -100.0
  k_d: 10.0
  k_theta: 2.0
  k4: 0.05
  k5: 0.0
  k6: 0.05
  k_logd: 2.0
  k_logtheta: 1.0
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
    log_progress:
      _target_: omniexp.env.shaping.LogPoseProgress
      k_logd: 2.0
      k_logtheta: 1.0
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
agent:
  _target_: omniexp.agents.ddpg.TD3
  actor_lr: 0.001
  critic_lr: 0.001
  gamma: 0.99
  tau: 0.005
  target_update_interval: 1
  grad_clip: null
  backend: manual
  batch_size: 64
  buffer_size: 10000
  learning_starts: 500
  noise:
    kind: gaussian
    sigma0: 0.5
    decay: 0.995
    decay_unit: episode
    sigma_min: 0.0
    theta: 0.15
  policy_noise: 0.2
  noise_clip: 0.5
  policy_delay: 2
trainer:
  total_steps: 150000
  updates_per_step: 1
  eval_interval: 5000
  checkpoint_interval: 10000
  log_interval: 250
  resume: false
  skip_done: false
  objective: final_position_error
  torch_threads: 1
  progress: false
  eval_images: true
  final_policy: best
ablation:
  step: 11
  name: a11_long_episodes
  change: env.max_episode_steps=800
