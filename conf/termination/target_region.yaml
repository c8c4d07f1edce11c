# The previous method [16]: end on entering the target region d <= d0.
defaults:
  - base_termination
  - _self_
rules:
  collision:
    _target_: omniexp.env.terminations.OnCollision
  out_of_map:
    _target_: omniexp.env.terminations.OnOutOfMap
  target_region:
    _target_: omniexp.env.terminations.TargetRegion
    d0: ${env.d0}
