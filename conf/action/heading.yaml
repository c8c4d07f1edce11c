# The previous method [16], Eq. 4: heading phi = pi a, a fixed step d per control step.
defaults:
  - base_heading
  - _self_
_target_: omniexp.env.actions.Heading
step_length: 0.1               # m, d
