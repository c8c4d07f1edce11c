"""Ctrl-C and SIGTERM during training: stop at the end of the current step, with a checkpoint.

While :func:`stop_on_signals` is active, the first SIGINT or SIGTERM only sets the trainer's
``stop_requested``; the training loop checks it once per step, writes its checkpoint and raises
:class:`~omniexp.errors.TrainingInterrupted`. A second signal interrupts at once
(KeyboardInterrupt), as Ctrl-C usually does; the checkpoint on disk is then the last complete
one (checkpoints are written atomically).
"""

from __future__ import annotations

import shlex
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Protocol

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Stoppable(Protocol):
    stop_requested: int


@contextmanager
def stop_on_signals(target: Stoppable) -> Iterator[None]:
    """Route SIGINT and SIGTERM to ``target.stop_requested`` while the block runs (main
    thread only; elsewhere signals keep their handlers)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        if target.stop_requested:
            raise KeyboardInterrupt
        target.stop_requested = signum

    previous = {s: signal.signal(s, handler) for s in SIGNALS}
    try:
        yield
    finally:
        for s, old in previous.items():
            signal.signal(s, old)


def exit_code(signum: int) -> int:
    """The shell's convention: 128 + the signal number (130 for SIGINT, 143 for SIGTERM)."""
    return 128 + signum


def resume_command(overrides: list[str], run_dir: Path) -> str:
    """The command that continues the run in ``run_dir``: its overrides, with
    ``trainer.resume=true`` and ``hydra.run.dir`` (also right for a sweep job)."""
    dropped = ("trainer.resume", "trainer.overwrite", "hydra.run.dir", "hydra.sweep.dir")
    keep = [o for o in overrides if o.lstrip("+~").split("=", 1)[0] not in dropped]
    args = [*keep, "trainer.resume=true", f"hydra.run.dir={run_dir}"]
    return "python -m omniexp.run " + " ".join(shlex.quote(a) for a in args)
