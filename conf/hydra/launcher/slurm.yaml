# Jobs on a Slurm cluster through submitit (hydra-submitit-launcher), one job per sweep point.
#   python -m omniexp.run -m hydra/launcher=slurm hydra.launcher.partition=cpu \
#       experiment=table5
# Run it on the cluster's login node from a checkout on a shared filesystem; results land in
# hydra.sweep.dir as with any other launcher. A timed-out job can be re-submitted with
# trainer.resume=true (continues from checkpoints/last.pt) and trainer.skip_done=true
# (skips finished jobs).
defaults:
  - submitit_slurm
  - _self_
timeout_min: 240               # minutes per job (sbatch --time)
cpus_per_task: 1               # matches trainer.torch_threads=1; raise both together
mem_gb: 4                      # GB per job (sbatch --mem)
partition: null                # sbatch --partition; set it for your cluster
account: null                  # sbatch --account, if your cluster needs one
array_parallelism: 64          # jobs of the array running at once
setup: null                    # shell lines run before the job, e.g. ["module load python/3.11"]
