# @package _global_
# Tune the reward coefficients k3..k6 (Table 4) with Hydra's Optuna sweeper (TPE), minimising
# the metrics.json key trainer.objective that the task returns (final_position_error here;
# e.g. trainer.objective=orientation_error_deg for the angle).
#   python -m omniexp.run -m hparams_search=optuna_k3_k6
#   python -m omniexp.run -m hparams_search=optuna_k3_k6 hydra.sweeper.n_trials=50 \
#       hydra/launcher=parallel hydra.sweeper.n_jobs=2
# The best trial is written to <sweep dir>/optimization_results.yaml.
# A study shared by several processes (or continued later): give them one storage, e.g.
#   python -m omniexp.run -m hparams_search=optuna_k3_k6 hydra.sweeper.storage=sqlite:///k3_k6.db
# run twice, at once or one after the other: Optuna numbers the trials across both and each
# process seeds its sampler with sampler.seed + its first trial number (omniexp.optuna_sweeper),
# so the second one proposes other points; sampler.seed=null seeds each process at random.
defaults:
  - override /hydra/sweeper: optuna
  - override /hydra/sweeper/sampler: tpe

trainer:
  objective: final_position_error

hydra:
  sweep:
    # trials may repeat a point of the discrete grid below: the trial number keeps folders
    # apart. It is Optuna's (the same across processes sharing a study), set by the sweeper.
    subdir: trial=${oc.select:hydra.job.env_set.OMNIEXP_OPTUNA_TRIAL,${hydra.job.num}},${omniexp_job_dir:${hydra.job.override_dirname},${seed}}
  sweeper:
    # hydra-optuna-sweeper's sweeper, with trial folders named by Optuna's trial number and a
    # per-process sampler seed for shared studies (omniexp/optuna_sweeper.py)
    _target_: hydra_plugins.omniexp_optuna_sweeper.shared_study_sweeper.SharedStudyOptunaSweeper
    direction: minimize
    study_name: k3_k6
    storage: null                # e.g. sqlite:///k3_k6.db (one machine), postgresql://... (many)
    n_trials: 20
    n_jobs: 1                    # trials per batch, run at once by a parallel launcher
    max_failure_rate: 1.0        # per batch: a failed trial (status.json "failed") is recorded
                                 # as FAIL in the study and the search goes on
    sampler:
      seed: 0
    params:
      reward.k3: range(1.0, 40.0, step=1.0)     # in-region bonus k3/d
      reward.k4: range(0.0, 20.0, step=0.5)     # orientation error
      reward.k5: range(0.0, 40.0, step=1.0)     # orientation change
      reward.k6: range(0.5, 10.0, step=0.5)     # distance
