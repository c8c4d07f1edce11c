"""Atomic checkpoints (through :func:`omniexp.atomic.write_atomic`) and their safe loading."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from omniexp.atomic import write_atomic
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


def save_checkpoint(state: dict[str, Any], path: str | Path) -> None:
    """Write ``state`` to ``path`` atomically: a crash or a full disk leaves the previous file
    intact (a full disk raises :class:`~omniexp.errors.DiskFullError` naming ``path``)."""
    write_atomic(path, lambda f: torch.save(state, f))


def nonfinite_tensors(state: Any, prefix: str = "") -> list[str]:
    """Keys of the floating-point tensors in a nested state dict that hold NaN or inf."""
    if isinstance(state, torch.Tensor):
        ok = not state.is_floating_point() or bool(torch.isfinite(state).all())
        return [] if ok else [prefix]
    if isinstance(state, dict):
        items = list(state.items())
    elif isinstance(state, list | tuple):
        items = list(enumerate(state))
    else:
        return []
    return [
        bad for k, v in items for bad in nonfinite_tensors(v, f"{prefix}.{k}" if prefix else str(k))
    ]


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Raises:
        CheckpointError: the file is missing, truncated, not a checkpoint, or holds NaN or
            inf network or optimiser values.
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
    bad = nonfinite_tensors(state.get("agent"), "agent")
    if bad:
        more = f" (and {len(bad) - 3} more)" if len(bad) > 3 else ""
        raise CheckpointError(
            f"checkpoint {path}: non-finite values in {', '.join(bad[:3])}{more}; "
            "a run cannot continue from it (restore an earlier copy or train again)"
        )
    return state
