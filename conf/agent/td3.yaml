# TD3 under the same trainer: twin critics, target-policy smoothing, delayed actor updates.
defaults:
  - ddpg
  - base_td3   # adds TD3's keys to the DDPG schema
  - _self_
_target_: omniexp.agents.ddpg.TD3
policy_noise: 0.2
noise_clip: 0.5
policy_delay: 2
