# (x, y, sin theta, cos theta): no wrap discontinuity at +-pi.
defaults:
  - base_state
  - _self_
_target_: omniexp.env.states.PoseSinCosState
normalize: false
