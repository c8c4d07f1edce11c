# The paper's rule: after entering d0, end as soon as the distance to the target grows.
defaults:
  - base_termination
  - _self_
rules:
  collision:
    _target_: omniexp.env.terminations.OnCollision
  out_of_map:
    _target_: omniexp.env.terminations.OnOutOfMap
  distance_increase:
    _target_: omniexp.env.terminations.DistanceIncrease
