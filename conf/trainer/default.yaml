defaults:
  - base_trainer
  - _self_
total_steps: 50000             # env steps
updates_per_step: 1            # learner updates per env step, a ratio: 0.25 = one per 4 env steps
eval_interval: 5000            # greedy evaluation every N env steps (0: only at the end)
checkpoint_interval: 10000     # checkpoint every N env steps (0: only at the end)
log_interval: 250
resume: false                  # continue from checkpoints/last.pt in the run directory
skip_done: false               # skip a job whose status.json says ok (re-run sweeps)
overwrite: false               # delete the run already in the run directory, then train afresh
objective: final_position_error   # metrics.json key the task returns (Optuna minimises it)
torch_threads: 1
progress: true
eval_images: true
final_policy: last             # last | best: report the best greedy evaluation's policy (keeps last_*)
candidate_actors: [online]     # the shipped policy is chosen among these on validation: online, target (Polyak average)
# Evaluation protocol: validation episodes at every evaluation (selection reads only them),
# test episodes at the end (metrics.json test_*); three seed streams that never overlap.
eval_episodes: 20
test_episodes: 100
eval_seed: 1
test_seed: 2
goal_position_tol: 0.02        # m: "within goal" in the *_within_goal_rate figures
goal_orientation_tol_deg: 1.0  # deg
