"""What a launch may do with its run folder: one process per folder (a lock), no silent
overwrite of a run already there, and a resume only of the config the run started with.

A folder *holds a run* when any of :data:`RUN_FILES` exists. Launching into it is refused
unless the launch says what to do with that run: ``trainer.resume=true`` (continue it; the
config must be the one it started with, except a larger ``trainer.total_steps``, which is
recorded in ``extensions.json``), ``trainer.skip_done=true`` (skip it if finished, else train
again) or ``trainer.overwrite=true`` (delete its files, :data:`CLEARED`, then train afresh).
Every refusal is a :class:`~omniexp.errors.RunDirError` and leaves the folder as it was.

Torch-free: called before the training stack is imported.
"""

from __future__ import annotations

import errno
import logging
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from omniexp.atomic import write_atomic, write_json
from omniexp.errors import RunDirError
from omniexp.runfiles import (
    RESOLVED_CONFIG,
    config_differences,
    read_json,
    read_resolved_config,
)

try:
    import fcntl
except ImportError:  # not POSIX: no lock (documented in docs/reliability.md)
    fcntl = None  # type: ignore[assignment]

log = logging.getLogger(__name__)

#: Files whose presence means the folder holds a run.
RUN_FILES = ("status.json", "metrics.json", "checkpoints/last.pt", RESOLVED_CONFIG)
#: What ``trainer.overwrite=true`` deletes (Hydra's ``.hydra/`` and the job's log stay).
CLEARED = (
    *RUN_FILES,
    "checkpoints",
    "layout.json",
    "evaluations.jsonl",
    "test_episodes.jsonl",
    "final_path.npy",
    "extensions.json",
    "robustness.json",
    "evaluation.json",
    "evaluation_reference.json",
    "tb",
)
LOCK_FILE = ".omniexp.lock"
EXTENSIONS = "extensions.json"
CHECKPOINT = Path("checkpoints") / "last.pt"
_UNWRITABLE = (errno.EROFS, errno.EACCES, errno.EPERM)


def dir_key(multirun: bool) -> str:
    """The option that chose the folder, for messages."""
    return "hydra.sweep.dir" if multirun else "hydra.run.dir"


class RunLock:
    """An exclusive ``flock`` on ``<run_dir>/.omniexp.lock`` holding the owner's pid.

    The kernel drops the lock when its holder exits, however it exits, so a lock is never
    stale; the file is deleted on :meth:`release` (a lock file left by a killed process is
    simply taken over)."""

    def __init__(self, run_dir: Path) -> None:
        self.path = Path(run_dir) / LOCK_FILE
        self.fd: int | None = None

    def acquire(self, key: str = "hydra.run.dir") -> RunLock:
        """Take the lock or raise RunDirError naming the holder's pid."""
        if fcntl is None:
            return self
        self.path.parent.mkdir(parents=True, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                os.close(fd)
                if exc.errno not in (errno.EAGAIN, errno.EACCES):
                    raise
                raise RunDirError(
                    f"{key}: {self.path.parent} is in use by another run (pid {self._holder()}); "
                    "wait for it to end or choose another folder"
                ) from None
            try:  # the holder we waited on may have deleted the file: lock the current one
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self.fd = fd
        return self

    def _holder(self) -> str:
        try:
            return self.path.read_text().strip() or "unknown"
        except OSError:
            return "unknown"

    def release(self) -> None:
        """Delete the lock file and drop the lock (idempotent)."""
        if self.fd is None:
            return
        self.path.unlink(missing_ok=True)
        os.close(self.fd)
        self.fd = None

    def __enter__(self) -> RunLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def run_files(run_dir: Path) -> list[str]:
    """The :data:`RUN_FILES` present in ``run_dir``."""
    return [name for name in RUN_FILES if (run_dir / name).exists()]


def _plain(cfg: DictConfig) -> dict[str, Any]:
    data = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(data, dict)
    return {str(k): v for k, v in data.items()}


#: Keys a resume may change because they select among policies and never touch the
#: training stream (recorded in ``extensions.json``).
SELECTION_KEYS = ("trainer.candidate_actors",)


def _selection_key(difference: str) -> bool:
    return any(difference.startswith((f"{k}:", f"{k}.")) for k in SELECTION_KEYS)


def resume_differences(stored: dict[str, Any], current: dict[str, Any]) -> list[str]:
    """What a resume may not change: :func:`config_differences` except a larger
    ``trainer.total_steps`` (a smaller one is listed: a run can be extended, not shortened)
    and the :data:`SELECTION_KEYS`."""
    old = (stored.get("trainer") or {}).get("total_steps")
    new = (current.get("trainer") or {}).get("total_steps")
    differences = [d for d in config_differences(stored, current) if not _selection_key(d)]
    if isinstance(old, int) and isinstance(new, int) and new > old:
        differences = [d for d in differences if not d.startswith("trainer.total_steps:")]
    return differences


def check_launch(cfg: DictConfig, run_dir: Path, multirun: bool = False) -> None:
    """Refuse a launch that would mix with or silently replace the run in ``run_dir``;
    with ``trainer.overwrite=true`` delete that run's files first.

    Raises:
        RunDirError: the folder holds a run and the launch does not say what to do with it,
            or a resume would continue it with another config.
    """
    t = cfg.trainer
    resume, skip_done = bool(t.resume), bool(t.skip_done)
    overwrite = bool(t.get("overwrite", False))
    if overwrite and resume:
        raise RunDirError("trainer.overwrite: cannot be combined with trainer.resume=true")
    present = run_files(run_dir)
    if resume:
        _check_resume(cfg, run_dir)
    elif present and overwrite:
        clear_run(run_dir)
    elif present and not skip_done:
        raise RunDirError(
            f"{dir_key(multirun)}: {run_dir} holds a run ({', '.join(present)}); resume it "
            "with trainer.resume=true, skip it if finished with trainer.skip_done=true, "
            "replace it with trainer.overwrite=true, or choose another folder"
        )


def _check_resume(cfg: DictConfig, run_dir: Path) -> None:
    if not (run_dir / CHECKPOINT).is_file():
        print(f"warning: nothing to resume in {run_dir}; starting from step 0", file=sys.stderr)
        return
    stored = read_resolved_config(run_dir)
    if stored is None:  # a run older than that record: nothing to compare with
        log.warning("%s has no %s; resuming without checking its config", run_dir, RESOLVED_CONFIG)
        return
    differences = resume_differences(stored, _plain(cfg))
    if differences:
        more = f" (and {len(differences) - 1} more)" if len(differences) > 1 else ""
        raise RunDirError(
            f"trainer.resume: {run_dir} was started with another config, {differences[0]}{more}; "
            f"resume it with the config in its {RESOLVED_CONFIG} (only trainer.total_steps "
            "may grow, and trainer.candidate_actors change) or launch into another folder"
        )


def clear_run(run_dir: Path) -> None:
    """``trainer.overwrite=true``: delete the files of the run in ``run_dir`` (:data:`CLEARED`)."""
    for name in CLEARED:
        path = run_dir / name
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)
    log.info("%s: the previous run's files deleted (trainer.overwrite=true)", run_dir)


def record_extension(cfg: DictConfig, run_dir: Path, step: int) -> None:
    """After a resume: if ``trainer.total_steps`` grew or a :data:`SELECTION_KEYS` value
    changed, write the new values into the run's ``resolved_config.yaml`` and append
    ``{from_total_steps, to_total_steps, at_step, time}`` (with ``changed``: ``{key: [from,
    to]}`` when a selection key changed) to ``extensions.json``. A grown run's
    ``status.json`` says ``running`` until the launch writes its outcome."""
    stored = read_resolved_config(run_dir)
    if stored is None:
        return
    current = _plain(cfg)
    old = (stored.get("trainer") or {}).get("total_steps")
    new = int(cfg.trainer.total_steps)
    grew = isinstance(old, int) and new > old
    changed = {}
    for key in SELECTION_KEYS:
        section, name = key.split(".")
        before, after = (stored.get(section) or {}).get(name), current[section].get(name)
        if before != after:
            changed[key] = [before, after]
            stored.setdefault(section, {})[name] = after
    if not grew and not changed:
        return
    entry: dict[str, Any] = {
        "from_total_steps": old,
        "to_total_steps": new if grew else old,
        "at_step": step,
        "time": time.time(),
    }
    if changed:
        entry["changed"] = changed
    record = read_json(run_dir / EXTENSIONS) or {"extensions": []}
    record["extensions"].append(entry)
    if grew:
        stored["trainer"]["total_steps"] = new
    write_atomic(run_dir / RESOLVED_CONFIG, OmegaConf.to_yaml(OmegaConf.create(stored)))
    write_json(run_dir / EXTENSIONS, record)
    status = read_json(run_dir / "status.json")
    if grew and status is not None:  # its "ok" was the shorter run's: not finished any more
        write_json(run_dir / "status.json", {**status, "status": "running", "error": None})
    log.info("%s: resumed with total_steps %s -> %d, changed %s", run_dir, old, new, changed)


def finished(run_dir: Path) -> bool:
    """True if ``status.json`` says the run in ``run_dir`` finished (``ok``)."""
    status = read_json(run_dir / "status.json")
    return bool(status and status.get("status") == "ok")


def check_argv(argv: list[str]) -> None:
    """Refuse ``hydra.run.dir=`` / ``hydra.sweep.dir=`` with an empty value before Hydra
    creates anything: it would write the run into the current directory."""
    for arg in argv:
        key, sep, value = arg.lstrip("+").partition("=")
        if sep and key in ("hydra.run.dir", "hydra.sweep.dir") and not value.strip("'\" "):
            raise RunDirError(
                f"{key}: must not be empty (the run's files would go into the current "
                "directory); give a folder"
            )


def unwritable_line(exc: BaseException) -> str | None:
    """One line for a run folder that cannot be written (read-only file system, no
    permission), found in ``exc``'s chain: Hydra reports it as ``Unable to configure handler
    'file'`` when it opens the job's log; ``None`` for other errors."""
    seen: BaseException | None = exc
    while seen is not None:
        if isinstance(seen, OSError) and seen.filename and seen.errno in _UNWRITABLE:
            target = Path(str(seen.filename))
            folder = target if target.is_dir() else target.parent
            reason = (seen.strerror or type(seen).__name__).lower()
            return f"run folder {folder}: cannot write there ({reason}); choose another folder"
        seen = seen.__cause__ or seen.__context__
    return None
