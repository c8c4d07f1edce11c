# (x, y, sin theta, cos theta): no wrap discontinuity at +-pi.
_target_: omniexp.env.states.PoseSinCosState
normalize: false
