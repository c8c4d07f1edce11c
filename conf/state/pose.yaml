# The paper, Eq. 5: (x, y, wrap(theta)).
_target_: omniexp.env.states.PoseState
normalize: false
