# End on collision, leaving the map, or reaching the target pose within tolerance: the
# reward's pose band (reward.position_tol / orientation_tol_deg, where the reward has one, so
# that the bonus and the stop move together), else 0.01 m and 0.5 deg.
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
    position_tol: ${oc.select:reward.position_tol,0.01}
    orientation_tol_deg: ${oc.select:reward.orientation_tol_deg,0.5}
