# goal_relative plus range sensing of the nearest obstacles (not in the paper: Eq. 5 leaves
# obstacles out of the state). Per obstacle: body-frame vector to its surface (<= range) and
# a proximity in [0, 1].
defaults:
  - base_obstacle_state
  - _self_
_target_: omniexp.env.states.GoalObstaclesState
normalize: false
fine_position_scale: 0.0         # m; > 0 adds tanh(offset / scale) features (0: off)
fine_orientation_scale_deg: 0.0  # deg; > 0 adds tanh(dtheta / scale)
n_obstacles: 2
sensing_range: 2.0
sense_walls: false               # + the nearest map edge (dx, dy, near) within range
path_direction: false            # + the shortest path's body-frame direction and detour
path_resolution: 0.1             # m; its grid spacing behind obstacles
sense_ahead: false               # + the clearance along the line to the target, within range
