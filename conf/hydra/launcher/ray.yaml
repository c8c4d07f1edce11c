# Jobs as Ray tasks through hydra-ray-launcher (pip install "omniexp[ray]").
#   python -m omniexp.run -m hydra/launcher=ray reward.k3=5,10 seed=0,1
# By default Ray starts a local cluster on this machine (one task per core). For a real
# cluster, start it with `ray start --head` (and `ray start --address=<head>:6379` on the
# workers), then point the sweep at it from a machine of the cluster:
#   python -m omniexp.run -m hydra/launcher=ray hydra.launcher.ray.init.address=<head>:6379 ...
# Every node needs omniexp installed and hydra.sweep.dir on a shared filesystem; the task
# writes its run folder where it runs.
# The whole launcher config is here (this file shadows the plugin's own `ray` config).
_target_: hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher
ray:
  init:                        # ray.init(**init)
    address: null              # null: a local cluster; <head>:6379 or auto for a running one
    # null: Ray's default. The plugin's own default (75 MB, for CI) makes ray.init refuse an
    # address ("When connecting to an existing cluster, object_store_memory must not be provided")
    object_store_memory: null
  remote:                      # ray.remote(**remote), per job
    num_cpus: 1                # matches trainer.torch_threads=1; raise both together
