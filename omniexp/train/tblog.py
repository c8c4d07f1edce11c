"""TensorBoard logging: one writer per run, namespaced scalars, HParams, trajectory images."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from torch.utils.tensorboard import SummaryWriter
from torch.utils.tensorboard.summary import hparams

from omniexp.runfiles import flatten_config


def flatten(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """``runfiles.flatten_config`` with TensorBoard HParams values: numbers, bools and
    strings as they are, None as "None", lists as their text."""
    out: dict[str, Any] = {}
    for key, value in flatten_config(dict(cfg)).items():
        if isinstance(value, tuple):
            value = str(list(value))
        out[key] = "None" if value is None else value
    return out


#: Operational keys that are no hyperparameters (they differ between a run and its resume).
NOT_HPARAMS = ("hydra.", "trainer.resume", "trainer.skip_done", "trainer.progress")


class RunLogger:
    """A SummaryWriter in ``log_dir``. ``purge_step`` hides the events of earlier writers in
    the same folder at or after that step (TensorBoard reads the writer's SessionLog START
    event), so a resumed run shows no duplicated steps."""

    def __init__(self, log_dir: str | Path, purge_step: int | None = None) -> None:
        self.writer = SummaryWriter(log_dir=str(log_dir), purge_step=purge_step)

    def __enter__(self) -> RunLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def scalars(self, values: Mapping[str, float], step: int, prefix: str = "") -> None:
        for key, value in values.items():
            self.writer.add_scalar(f"{prefix}{key}", float(value), step)

    def figure(self, tag: str, fig: Any, step: int) -> None:
        self.writer.add_figure(tag, fig, step, close=False)

    def hparams(self, config: Mapping[str, Any], metrics: Mapping[str, float], step: int) -> None:
        """HParams tab entry in this run's own writer (not a sub-run, as ``add_hparams``
        makes): the flattened config against the final ``metrics``, logged as ``hparam/<k>``
        scalars at ``step``."""
        flat = flatten(config)
        hp = {k: v for k, v in flat.items() if not k.startswith(NOT_HPARAMS)}
        metric_dict = {f"hparam/{k}": float(v) for k, v in metrics.items()}
        exp, ssi, sei = hparams(hp, metric_dict)
        file_writer = self.writer._get_file_writer()
        for summary in (exp, ssi, sei):
            file_writer.add_summary(summary, step)
        for key, value in metric_dict.items():
            self.writer.add_scalar(key, value, step)

    def flush(self) -> None:
        """Block until every event so far is written to disk."""
        self.writer.flush()

    def close(self) -> None:
        self.writer.flush()
        self.writer.close()
