# The paper, Eq. 6: three wheel speeds, a in [-1, 1]^3 -> 5 pi a rad/s.
defaults:
  - base_wheel_speeds
  - _self_
_target_: omniexp.env.actions.WheelSpeeds
power: 1.0         # wheel speed = 5 pi sign(a) |a|^power rad/s; 1: the paper (Eq. 6)
