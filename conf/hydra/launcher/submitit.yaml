# Jobs as local subprocesses through submitit (hydra-submitit-launcher): the code path a
# Slurm cluster uses (hydra/launcher=slurm), runnable on one machine.
#   python -m omniexp.run -m hydra/launcher=submitit reward.k3=5,10 seed=0,1
# submitit starts every job of a batch at once; its logs go to <sweep dir>/.submitit/<job id>/.
defaults:
  - submitit_local
  - _self_
timeout_min: 120               # minutes per job
cpus_per_task: 1               # matches trainer.torch_threads=1
