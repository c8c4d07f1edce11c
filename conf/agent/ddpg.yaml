# DDPG with Table 3's hyperparameters.
defaults:
  - base_ddpg
  - _self_
_target_: omniexp.agents.ddpg.DDPG
actor_lr: 1.0e-4
critic_lr: 1.0e-3
gamma: 0.9
tau: 0.001
target_update_interval: 1      # C
grad_clip: null
backend: manual                # manual: hand-written backward (fast) | autograd: plain torch; same numbers
# CAPS (Mysore et al. 2021) smoothness in the actor loss, squared distances: caps_temporal *
# |mu(s) - mu(s')|^2 over replayed steps, caps_spatial * |mu(s) - mu(s + n)|^2 with
# n ~ N(0, caps_sigma^2) per observation entry. 0: off (the paper).
caps_temporal: 0.0
caps_spatial: 0.0
caps_sigma: 0.05
# lambda * mean(u^2) in the actor loss, u the actor's output before its tanh: keeps the actor
# out of the saturated tanh, where its gradient vanishes. 0: off (the paper).
preactivation_penalty: 0.0
# The critic's search as the actor's target (omniexp/agents/search.py): at each actor update
# the first search_states states of the batch rate search_samples random actions with the
# critics; where the best beats the actor's action by more than search_margin, the actor loss
# adds search_weight * |mu(s) - a*|^2 / B. 0 samples: off (the paper).
search_samples: 0
search_states: 64
search_margin: 1.0
search_weight: 5.0
batch_size: 64                 # M
buffer_size: 10000             # |D|
learning_starts: 500           # P, random-action steps before learning
# n-step returns (omniexp/train/nstep.py): each stored transition carries the discounted sum
# of its next n rewards and bootstraps gamma^n later (fewer steps where the episode ends).
n_step: 1                      # 1: one-step targets (the paper)
noise:
  # N = 0.5 * 0.995^n: sigma0 in units of the normalised action (fraction of 5 pi rad/s),
  # n = finished training episodes (decay_unit: episode) or env steps (step).
  kind: gaussian               # gaussian | ou
  sigma0: 0.5
  decay: 0.995
  decay_unit: episode
  sigma_min: 0.0
  theta: 0.15                  # OU mean reversion (ou only)
her:
  # Hindsight relabelling (Andrychowicz et al. 2017; omniexp/train/hindsight.py): each
  # transition is stored `goals` more times with a pose reached later in its episode as the
  # target (future) or the episode's last pose (final). Needs a goal-relative state.
  goals: 0                     # 0: off
  strategy: future             # future | final
  # Only relabel with targets in straight sight of every pose a copy's return reads (the
  # path distance progress, reward.terms.progress.distance=path, is then the straight one).
  line_of_sight: false
