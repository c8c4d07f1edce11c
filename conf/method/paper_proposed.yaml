# @package _global_
# The proposed method (paper section 3): state (x, y, theta) (Eq. 5), three wheel speeds (Eq. 6),
# reward R1..R6 (Eq. 8-9), and the episode ends when the distance grows after entering d0.
defaults:
  - override /state: pose
  - override /action: wheel_speeds
  - override /termination: distance_increase
  - override /reward: paper
