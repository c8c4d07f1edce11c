"""Hydra launcher plugin ``hydra/launcher=population`` (omniexp population training)."""
