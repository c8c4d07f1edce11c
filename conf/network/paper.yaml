# Tables 1-2: 32 -> 256 -> 32, tanh. Input and output sizes come from the env's state and
# action definitions. Table 1 prints 6 actor outputs, but the action is the 3 wheel speeds
# (Eq. 6) and the critic takes 6 = 3 + 3 inputs, so the actor has 3 outputs.
defaults:
  - base_network
  - _self_
actor_hidden: [32, 256, 32]
critic_hidden: [32, 256, 32]
activation: tanh
