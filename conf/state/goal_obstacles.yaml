# goal_relative plus range sensing of the nearest obstacles (not in the paper: Eq. 5 leaves
# obstacles out of the state). Per obstacle: body-frame vector to its surface (<= range) and
# a proximity in [0, 1].
defaults:
  - base_obstacle_state
  - _self_
_target_: omniexp.env.states.GoalObstaclesState
normalize: false
n_obstacles: 2
sensing_range: 2.0
