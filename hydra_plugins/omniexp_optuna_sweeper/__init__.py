"""Hydra sweeper plugin: the Optuna sweeper for shared studies (:mod:`omniexp.optuna_sweeper`)."""
