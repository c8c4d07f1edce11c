# Target offset in the robot frame, wrap(theta_t - theta), and (x, y) for the fixed layout.
defaults:
  - base_goal_state
  - _self_
_target_: omniexp.env.states.GoalRelativeState
normalize: false
fine_position_scale: 0.0         # m; > 0 adds tanh(offset / scale) features (0: off)
fine_orientation_scale_deg: 0.0  # deg; > 0 adds tanh(dtheta / scale)
