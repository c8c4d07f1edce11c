# SAC (omniexp/agents/sac.py) under the same trainer: a squashed Gaussian actor, twin critics,
# the temperature tuned toward an entropy of -act_dim. The learning rates, gamma and tau are
# SB3's SAC defaults; batch, buffer, n-step and hindsight keys are the trainer's, as for DDPG.
defaults:
  - ddpg
  - base_sac   # adds SAC's keys to the DDPG schema
  - _self_
_target_: omniexp.agents.sac.SAC
backend: autograd
actor_lr: 3.0e-4               # also the temperature's
critic_lr: 3.0e-4
gamma: 0.99
tau: 0.005
ent_coef: 1.0                  # alpha: its start value (auto_entropy) or fixed
auto_entropy: true
target_entropy: null           # nats; null: -act_dim
noise:
  sigma0: 0.0                  # SAC explores by sampling its policy: no added noise
  sigma_min: 0.0
