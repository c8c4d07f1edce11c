# @package _global_
# One policy for any pose on any layout: every training episode draws a new obstacle layout
# (the paper's distribution: 4 obstacles, diameters 1.5-2.5 m), a random free start and a
# random free target pose at least 1 m away. Validation and test episodes come from layouts
# training never draws (omniexp/env/tasks.py). The learner is experiment=best's (TD3, the
# goal-relative state with obstacle sensing and fine goal features, log-progress shaping
# ending on the pose within 0.01 m and 0.5 deg) with a replay buffer and batch sized for a
# task that changes every episode, and an exploration floor. On top of that, each measured
# as a row of docs/results.md ("One policy for any pose"):
#   a1  env.task.obstacle_curriculum_episodes=500: layouts grow from 0 to 4 obstacles
#   a2  agent.her.goals=4: hindsight relabelling, the buffer holding the same 300k env
#       steps of history (1.5M transitions)
#   a3  state.fine_position_scale=0.05, state.fine_orientation_scale_deg=2: goal features
#       fine enough for the last centimetres and degrees
#   a4  trainer.final_policy=best: ship the policy of the best validation result
#   a7  trainer.final_policy=last trainer.candidate_actors=[target]: ship the last target
#       actor (the Polyak average of the online actor), selected on nothing (replaces a4)
#   a8  env.num_envs=16 trainer.updates_per_step=0.25: 16 robots at once (each its own
#       layout, start and target), one update per 4 robot-steps; the curriculum counts each
#       robot's own episodes (32 x 16 ~ 500); 1M robot-steps (the preset since a9 was
#       measured: twice the budget, a9, did not do better; docs/results.md)
#   a12 network.critic_layer_norm=true: a LayerNorm before each hidden activation of the
#       critics (fewer collisions)
#   a17 agent.gamma=0.98: landing on the pose a step earlier is worth (1 - gamma) x 100 = 2,
#       more than the critic's error (ends the heading cycle at the target)
#   a20 agent.n_step=3: 3-step returns (a17's collisions, 9.6% of the test episodes, down
#       to 1.4%)
#   a24 network.critic_hidden=[256,256]: a wider critic (the off-heading stalls at the
#       target from 1.6% to 0.7% of the episodes)
#   a27 agent.batch_size=256: each update reads twice the transitions (SB3's TD3 default);
#       the preset since row a27 met its rule (docs/results.md)
#   python -m omniexp.run experiment=any_pose
#   python -m omniexp.run -m experiment=any_pose seed=0,1,2,3,4
defaults:
  - override /agent: td3
  - override /state: goal_obstacles
  - override /reward: shaped
  - override /termination: pose_reached
state:
  normalize: true
  fine_position_scale: 0.05
  fine_orientation_scale_deg: 2
reward:
  k_logd: 2.0
  k_logtheta: 1.0
env:
  max_episode_steps: 800
  task:
    start: random
    target: random
    layout: random
    min_target_distance: 1.0
    obstacle_curriculum_episodes: 32   # per robot: 16 robots x 32 episodes ~ 500
  num_envs: 16
network:
  critic_hidden: [256, 256]
  critic_layer_norm: true
agent:
  gamma: 0.98
  n_step: 3
  tau: 0.005
  actor_lr: 1.0e-3
  batch_size: 256
  buffer_size: 1500000
  her:
    goals: 4
  noise:
    sigma0: 0.5
    decay: 0.995
    sigma_min: 0.05            # keeps exploring after the first ~400 episodes
trainer:
  total_steps: 1000000         # robot-steps (env steps summed over the 16 robots)
  updates_per_step: 0.25
  eval_interval: 100000
  checkpoint_interval: 500000
  eval_episodes: 20
  test_episodes: 200
  final_policy: last
  candidate_actors: [target]
