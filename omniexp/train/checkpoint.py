"""Atomic checkpoints: write to a temporary file in the same folder, then rename."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

from omniexp.errors import CheckpointError  # re-exported from here, as before

#: What a checkpoint holds besides tensors and plain containers: numpy arrays (replay buffer,
#: paths, RNG states). Loading allows only these, so a crafted file cannot run code
#: (``torch.load(weights_only=True)``).
_NUMPY_CORE: Any = np._core if hasattr(np, "_core") else np.core  # numpy 1.x: np.core
#: ``bytes``: numpy pickles an empty array's data as a ``bytes()`` call (a checkpoint taken before
#: the first evaluation holds one, the empty path); constructing bytes runs no code.
_NUMPY_GLOBALS = [_NUMPY_CORE.multiarray._reconstruct, np.ndarray, np.dtype, bytes] + [
    getattr(np.dtypes, name) for name in dir(np.dtypes) if name.endswith("DType")
]

_UMASK = os.umask(0)
os.umask(_UMASK)


def save_checkpoint(state: dict[str, Any], path: str | Path) -> None:
    """Write ``state`` to ``path`` atomically: a crash leaves the previous file intact."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(state, f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; a checkpoint is an ordinary file
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Raises:
        CheckpointError: the file is missing, truncated or not a checkpoint.
    """
    path = Path(path)
    try:
        with torch.serialization.safe_globals(_NUMPY_GLOBALS):
            state = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError as exc:
        raise CheckpointError(f"checkpoint {path}: file not found") from exc
    except Exception as exc:  # torch raises many kinds on corrupt files
        first = str(exc).strip().splitlines()[0].split(". ")[0] if str(exc).strip() else ""
        raise CheckpointError(
            f"checkpoint {path}: unreadable, truncated or corrupt ({type(exc).__name__}: {first})"
        ) from exc
    if not isinstance(state, dict) or "format" not in state:
        raise CheckpointError(f"checkpoint {path}: not an omniexp checkpoint")
    return state
