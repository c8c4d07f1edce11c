# @package _global_
# The previous method [16] (paper section 3.1): state (x, y) (Eq. 3), a heading with a fixed
# step d = 0.1 m (Eq. 4), position-only reward, and the episode ends on entering d0.
defaults:
  - override /state: xy
  - override /action: heading
  - override /termination: target_region
  - override /reward: previous
action:
  step_length: 0.1
