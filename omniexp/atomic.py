"""One way to write a run's files: atomically, so that a kill or a full disk leaves either the
previous file or the new one, never a truncated one.

Every file a run writes (``status.json``, ``metrics.json``, ``layout.json``,
``resolved_config.yaml``, ``evaluations.jsonl``, ``final_path.npy``, ``checkpoints/last.pt``)
goes through :func:`write_atomic`: a temporary file in the same folder, flushed and fsynced,
then renamed over the target. A full disk is reported as :class:`~omniexp.errors.DiskFullError`
naming the file.
"""

from __future__ import annotations

import errno
import io
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

from omniexp.errors import DiskFullError

_UMASK = os.umask(0)
os.umask(_UMASK)
_FULL = (errno.ENOSPC, errno.EDQUOT)
#: What torch's zip writer says when the file system refuses a write (it does not keep errno).
_TORCH_WRITE_FAILED = ("unexpected pos", "file write failed")
#: Below this much free space a refused torch write is taken for a full disk [bytes].
_LOW_SPACE = 64 * 2**20

Content = bytes | str | Callable[[IO[bytes]], None]


def _disk_full(exc: BaseException, folder: Path) -> bool:
    if isinstance(exc, OSError):
        return exc.errno in _FULL
    if isinstance(exc, RuntimeError) and any(t in str(exc) for t in _TORCH_WRITE_FAILED):
        try:
            return shutil.disk_usage(folder).free < _LOW_SPACE
        except OSError:
            return False
    return False


def write_atomic(path: str | Path, content: Content) -> None:
    """Write ``content`` (bytes, text, or a function writing to a binary file) to ``path``
    atomically: temp file in the same folder, fsync, rename. On any failure the previous
    file is intact and the temp file removed.

    Raises:
        DiskFullError: the file system is full (``no space left on device: <path>``).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            if callable(content):
                content(f)
            else:
                f.write(content.encode() if isinstance(content, str) else content)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; a run's files are ordinary files
        os.replace(tmp, path)
    except BaseException as exc:
        Path(tmp).unlink(missing_ok=True)
        if _disk_full(exc, path.parent):
            raise DiskFullError(f"no space left on device: {path}") from exc
        raise


def write_json(path: str | Path, data: dict[str, Any]) -> None:
    """A JSON object, indented and with sorted keys, written atomically."""
    write_atomic(path, json.dumps(data, indent=2, sort_keys=True))


def write_jsonl(path: str | Path, rows: list[dict[str, Any]]) -> None:
    """JSON lines, one row each, written atomically."""
    write_atomic(path, "".join(json.dumps(row) + "\n" for row in rows))


def read_jsonl(path: str | Path) -> list[dict[str, Any]]:
    """The rows :func:`write_jsonl` (or an appending writer) left, blank lines skipped; none
    when the file does not exist."""
    path = Path(path)
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def write_npy(path: str | Path, array: np.ndarray) -> None:
    """A numpy array as ``.npy``, written atomically."""
    buf = io.BytesIO()
    np.save(buf, array)
    write_atomic(path, buf.getvalue())
