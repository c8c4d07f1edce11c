# The paper, Eq. 6: three wheel speeds, a in [-1, 1]^3 -> 5 pi a rad/s.
defaults:
  - base_action
  - _self_
_target_: omniexp.env.actions.WheelSpeeds
