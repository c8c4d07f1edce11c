# Target offset in the robot frame, wrap(theta_t - theta), and (x, y) for the fixed layout.
defaults:
  - base_state
  - _self_
_target_: omniexp.env.states.GoalRelativeState
normalize: false
