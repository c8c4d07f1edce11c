# @package _global_
# Ablation step 8 = step 7 + fine goal features tanh(offset / 0.2 m), tanh(dtheta / 10 deg):
# normalised, a 1 cm offset is otherwise 0.0007 of the input range.
defaults:
  - a7_log_progress
  - _self_
ablation:
  step: 8
  name: a8_fine_state
state:
  fine_position_scale: 0.2
  fine_orientation_scale_deg: 10.0
