# @package _global_
# Tiny budgets for a quick check that everything runs (a few seconds per run), e.g.
#   python -m omniexp.run experiment=smoke
#   python -m omniexp.run -m experiment=smoke reward.k3=5,10 seed=0,1
# Add another preset's pieces on the command line: experiment=smoke method=paper_previous.
trainer:
  total_steps: 300
  eval_interval: 150
  checkpoint_interval: 150
  log_interval: 50
  progress: false
  eval_images: false
agent:
  learning_starts: 100
env:
  max_episode_steps: 100
