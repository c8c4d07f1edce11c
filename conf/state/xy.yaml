# The previous method [16], Eq. 3: (x, y).
defaults:
  - base_state
  - _self_
_target_: omniexp.env.states.XYState
normalize: false
