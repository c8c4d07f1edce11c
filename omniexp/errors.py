"""The errors that mean "the user asked for something wrong", as opposed to bugs.

Torch-free, so the command line can report a bad config without importing the training stack;
:mod:`omniexp.build` and :mod:`omniexp.train.checkpoint` re-export them.
"""

from __future__ import annotations


class ConfigError(ValueError):
    """A configuration value that is out of range, of the wrong type, or unknown."""


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be read or does not fit the run."""
