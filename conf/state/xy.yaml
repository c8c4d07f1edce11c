# The previous method [16], Eq. 3: (x, y).
_target_: omniexp.env.states.XYState
normalize: false
