"""The errors that mean "the user asked for something wrong", as opposed to bugs.

Torch-free, so the command line can report a bad config without importing the training stack;
:mod:`omniexp.build` and :mod:`omniexp.train.checkpoint` re-export them.
"""

from __future__ import annotations

from omegaconf.errors import OmegaConfBaseException


class ConfigError(ValueError):
    """A configuration value that is out of range, of the wrong type, or unknown."""


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be read or does not fit the run."""


class RunDirError(ConfigError):
    """A launch refused because of what its run folder holds (a run, another process's lock);
    the folder is left exactly as it was."""


class DiskFullError(OSError):
    """A run file could not be written because the file system is full."""


class TrainingInterrupted(BaseException):
    """SIGINT or SIGTERM stopped training at a step boundary, after a checkpoint was written.

    A BaseException, like KeyboardInterrupt: ``except Exception`` blocks let it through."""

    def __init__(self, signum: int, step: int, checkpoint: str) -> None:
        super().__init__(f"interrupted at step {step}")
        self.signum, self.step, self.checkpoint = signum, step, checkpoint


#: Errors in what the user asked for, as opposed to bugs.
USER_ERRORS = (ConfigError, CheckpointError, OmegaConfBaseException)
