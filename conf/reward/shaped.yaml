# Minimum-time shaping (not the paper): pay progress in position and orientation, a bonus
# on reaching the pose, small penalties on distance, orientation error and turning. Pair it
# with termination=pose_reached, which stops on the same band (position_tol /
# orientation_tol_deg).
defaults:
  - base_shaped_reward
  - _self_
scale: 1.0
r1: -100.0          # collision
r2: -100.0          # leaving the map
k_d: 10.0           # per metre of progress
k_theta: 2.0        # per radian of orientation progress
k4: 0.05            # orientation error [rad]
k5: 0.0             # orientation change per step [rad]
k6: 0.05            # distance [m]
k_logd: 0.0         # per e-fold of distance progress (log shaping, 0 = off)
k_logtheta: 0.0     # per e-fold of orientation-error progress
bonus: 100.0
position_tol: 0.01  # m
orientation_tol_deg: 0.5
terms:
  collision:
    _target_: omniexp.env.rewards.CollisionPenalty
    value: ${reward.r1}
  out_of_map:
    _target_: omniexp.env.rewards.OutOfMapPenalty
    value: ${reward.r2}
  progress:
    _target_: omniexp.env.shaping.PoseProgress
    k_d: ${reward.k_d}
    k_theta: ${reward.k_theta}
    distance: euclidean  # euclidean | path (around the obstacles; omniexp/sim/geodesic.py)
    resolution: 0.1      # [m] grid spacing of the path distance behind obstacles
    crash_progress: true # the step ending in a collision / off the map pays its progress
    clearance: 0.0       # [m] margin the path keeps from obstacles and the edge (path)
  log_progress:
    _target_: omniexp.env.shaping.LogPoseProgress
    k_logd: ${reward.k_logd}
    k_logtheta: ${reward.k_logtheta}
  orientation:
    _target_: omniexp.env.rewards.OrientationPenalty
    k4: ${reward.k4}
  orientation_change:
    _target_: omniexp.env.rewards.OrientationChangePenalty
    k5: ${reward.k5}
  distance:
    _target_: omniexp.env.rewards.DistancePenalty
    k6: ${reward.k6}
  pose_reached:
    _target_: omniexp.env.shaping.PoseReachedBonus
    value: ${reward.bonus}
    position_tol: ${reward.position_tol}
    orientation_tol_deg: ${reward.orientation_tol_deg}
