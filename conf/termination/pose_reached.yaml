# End on collision, leaving the map, or reaching the target pose within tolerance.
defaults:
  - base_termination
  - _self_
rules:
  collision:
    _target_: omniexp.env.terminations.OnCollision
  out_of_map:
    _target_: omniexp.env.terminations.OnOutOfMap
  pose_reached:
    _target_: omniexp.env.terminations.PoseReached
    position_tol: 0.01
    orientation_tol_deg: 0.5
