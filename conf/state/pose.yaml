# The paper, Eq. 5: (x, y, wrap(theta)).
defaults:
  - base_state
  - _self_
_target_: omniexp.env.states.PoseState
normalize: false
