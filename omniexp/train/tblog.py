"""TensorBoard logging: one writer per run, namespaced scalars, HParams, trajectory images."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from torch.utils.tensorboard import SummaryWriter
from torch.utils.tensorboard.summary import hparams


def flatten(cfg: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten a nested mapping to ``a.b.c`` keys; lists become strings."""
    out: dict[str, Any] = {}
    for key, value in cfg.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{name}."))
        elif isinstance(value, bool | int | float | str) or value is None:
            out[name] = "None" if value is None else value
        else:
            out[name] = str(value)
    return out


class RunLogger:
    """A SummaryWriter in ``log_dir``. ``purge_step`` drops events at or after that step,
    so a resumed run shows no duplicated steps."""

    def __init__(self, log_dir: str | Path, purge_step: int | None = None) -> None:
        self.writer = SummaryWriter(log_dir=str(log_dir), purge_step=purge_step)

    def scalars(self, values: Mapping[str, float], step: int, prefix: str = "") -> None:
        for key, value in values.items():
            self.writer.add_scalar(f"{prefix}{key}", float(value), step)

    def figure(self, tag: str, fig: Any, step: int) -> None:
        self.writer.add_figure(tag, fig, step, close=False)

    def hparams(self, config: Mapping[str, Any], metrics: Mapping[str, float]) -> None:
        """HParams tab entry: the flattened config against final metrics, in this writer."""
        flat = flatten(config)
        hp = {k: v for k, v in flat.items() if not k.startswith("hydra")}
        metric_dict = {f"hparam/{k}": float(v) for k, v in metrics.items()}
        exp, ssi, sei = hparams(hp, metric_dict)
        file_writer = self.writer._get_file_writer()
        for summary in (exp, ssi, sei):
            file_writer.add_summary(summary)
        for key, value in metric_dict.items():
            self.writer.add_scalar(key, value)

    def close(self) -> None:
        self.writer.flush()
        self.writer.close()
