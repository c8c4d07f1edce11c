# omniexp: the composed run configuration. Each group below is one pluggable piece.
defaults:
  - base_config                # omniexp.schema: types and allowed keys
  - env: paper
  - state: pose
  - action: wheel_speeds
  - reward: paper
  - termination: distance_increase
  - network: paper
  - agent: ddpg
  - trainer: default
  - method: null               # paper_proposed | paper_previous: sets the four groups above
  - _self_
  - ablation: null             # a0_paper ... a11_long_episodes: ablation steps (conf/ablation/)
  - experiment: null
  - hparams_search: null

# Seeds python, numpy, torch, the env and the noise. The obstacle layout has its own seed,
# env.obstacles.layout_seed, so that seeds can vary with the layout fixed.
seed: 0

# Launchers for -m sweeps (conf/hydra/launcher/): basic (default, one job after another),
# parallel (joblib, 2 local processes), submitit (local subprocesses), slurm (a cluster).
hydra:
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    # readable job folders: the overrides except the seed, then the seed
    subdir: ${omniexp_job_dir:${hydra.job.override_dirname},${seed}}
  job:
    name: omniexp              # Slurm job name, <run dir>/omniexp.log, the --help header
    chdir: false
    config:
      override_dirname:
        kv_sep: "="
        item_sep: ","
        exclude_keys: [seed, trainer.skip_done, trainer.resume, trainer.overwrite, trainer.progress, hydra.launcher.n_jobs]
  callbacks:
    # a single run's bad value: one error line before the run folder is created
    validate_first:
      _target_: omniexp.build.ValidateFirst
    # a -m sweep ends with: jobs ok / failed / skipped and the report command
    sweep_summary:
      _target_: omniexp.summary.SweepSummary
  hydra_logging:
    loggers:
      alembic:                 # optuna's storage set-up: 7 INFO lines at the start of a sweep
        level: WARNING
