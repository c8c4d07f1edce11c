# Local parallel jobs through the joblib plugin (hydra-joblib-launcher):
#   python -m omniexp.run -m hydra/launcher=parallel reward.k3=5,10,20 seed=0,1,2
# Two worker processes (this machine's two cores). Each job runs torch with
# trainer.torch_threads threads (1 by default), so jobs do not oversubscribe the cores;
# raise n_jobs with the core count: hydra.launcher.n_jobs=8.
defaults:
  - joblib
  - _self_
n_jobs: 2
