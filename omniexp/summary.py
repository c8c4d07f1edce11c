"""What a run and a sweep tell the user when they start and end.

A run logs (console and ``<run dir>/omniexp.log``, through Hydra's job logging) its folder at
the start, and at the end one result line (final position and orientation error, success or
why not, wall time, steps/s) and the TensorBoard command for its folder.

A ``-m`` sweep ends with one line of jobs ok / failed / skipped and the report command
(:class:`SweepSummary`, a Hydra callback in ``conf/config.yaml``). It counts from the job
folders (``.hydra/`` rewritten by each launch, ``status.json``), not from Hydra's job returns,
so that it works with every launcher, including those whose jobs run in other processes
(joblib, submitit, population workers).
"""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any

from hydra.core.utils import JobReturn, JobStatus
from hydra.experimental.callback import Callback
from omegaconf import DictConfig

log = logging.getLogger(__name__)


def run_started(run_dir: Path) -> None:
    """The first line of a run: where it writes."""
    log.info("run folder: %s", run_dir)


def outcome(metrics: dict[str, Any]) -> str:
    """``success`` or why not (collision, out of map, ended outside d0 by a termination rule
    or by the step limit), with the episode's length."""
    steps = metrics.get("episode_length")
    after = f" after {steps} steps" if steps is not None else ""
    ended = str(metrics.get("termination") or "truncated")
    how = "truncated at the step limit" if ended == "truncated" else f"ended by {ended}"
    if metrics.get("success"):
        return f"success ({how}{after})"
    if metrics.get("collision"):
        return f"no success: collision{after}"
    if metrics.get("out_of_map"):
        return f"no success: out of map{after}"
    return f"no success: outside d0, {how}{after}"


def result_line(metrics: dict[str, Any], run_wall_time: float | None = None) -> str:
    """One line for ``metrics.json``: errors, outcome, training time and speed, and the run's
    wall time in all (``status.json``: with start-up, build and the final evaluation)."""
    policy = ""
    if "selected_step" in metrics:
        actor = metrics.get("selected_actor", "online")
        which = "target actor" if actor == "target" else "best evaluated policy"
        policy = f" ({which}, step {metrics['selected_step']})"
    steps = metrics.get("env_steps")
    in_all = f", {run_wall_time:.1f} s in all" if run_wall_time is not None else ""
    return (
        f"result{policy}: final position error {float(metrics['final_position_error']):.3g} m, "
        f"orientation error {float(metrics['orientation_error_deg']):.3g} deg, "
        f"{outcome(metrics)}; wall time: {steps if steps is not None else '?'} steps in "
        f"{float(metrics.get('wall_time_s', 0.0)):.1f} s "
        f"({float(metrics.get('steps_per_second', 0.0)):.0f} steps/s){in_all}"
    )


def run_finished(run_dir: Path, metrics: dict[str, Any]) -> None:
    """The last lines of a run: its result and how to look at it."""
    wall = _status(run_dir).get("wall_time_s")
    log.info("%s", result_line(metrics, float(wall) if wall is not None else None))
    log.info("tensorboard --logdir %s", run_dir / "tb")


#: Folders of a job directory that hold no job directories (not walked).
_NOT_JOBS = {".hydra", "tb", "checkpoints", ".submitit", "report"}


def _mtime(path: Path) -> int | None:
    try:
        return path.stat().st_mtime_ns
    except OSError:
        return None


def job_stamps(sweep_dir: Path) -> dict[Path, tuple[int | None, int | None]]:
    """Every job folder under ``sweep_dir`` (one with ``.hydra/overrides.yaml``) -> the
    modification times of its ``.hydra/overrides.yaml`` and ``status.json``."""
    stamps: dict[Path, tuple[int | None, int | None]] = {}
    for folder, dirs, _ in os.walk(sweep_dir):
        dirs[:] = [d for d in dirs if d not in _NOT_JOBS]
        job = Path(folder)
        launched = _mtime(job / ".hydra" / "overrides.yaml")
        if launched is not None:
            stamps[job] = (launched, _mtime(job / "status.json"))
    return stamps


def _status(job: Path) -> dict[str, Any]:
    try:
        status = json.loads((job / "status.json").read_text())
    except (OSError, ValueError):
        return {}
    return status if isinstance(status, dict) else {}


def count_jobs(
    before: dict[Path, tuple[int | None, int | None]],
    after: dict[Path, tuple[int | None, int | None]],
    failed_here: set[Path] | None = None,
) -> dict[str, list[Path]]:
    """The jobs of one launch (``.hydra/`` written since ``before``) by outcome: ``ok`` and
    ``failed`` (a status.json written by this launch, or none), ``skipped`` (finished before,
    status.json untouched: ``trainer.skip_done``). ``failed_here``: jobs known to have failed
    in this process (Hydra's job returns), whatever their files say."""
    counts: dict[str, list[Path]] = {"ok": [], "failed": [], "skipped": []}
    for job, (launched, status_time) in sorted(after.items()):
        if before.get(job, (None, None))[0] == launched:
            continue  # not part of this launch
        status = _status(job).get("status")
        if job in (failed_here or set()):
            counts["failed"].append(job)
        elif status_time is not None and status_time == before.get(job, (None, None))[1]:
            counts["skipped" if status == "ok" else "failed"].append(job)
        else:
            counts["ok" if status == "ok" else "failed"].append(job)
    return counts


def sweep_lines(sweep_dir: Path, counts: dict[str, list[Path]], shown: int = 5) -> list[str]:
    """The sweep's summary: counts, the first failed jobs with their errors, the report."""
    total = sum(len(v) for v in counts.values())
    jobs = f"{total} job{'' if total == 1 else 's'}"
    lines = [
        f"sweep: {jobs}, {len(counts['ok'])} ok, {len(counts['failed'])} failed, "
        f"{len(counts['skipped'])} skipped (already done) in {sweep_dir}"
    ]
    for job in counts["failed"][:shown]:
        error = _status(job).get("error") or "no status.json"
        lines.append(f"  failed: {job.relative_to(sweep_dir)}: {error}")
    if len(counts["failed"]) > shown:
        lines.append(f"  ... and {len(counts['failed']) - shown} more failed jobs")
    if (sweep_dir / "optimization_results.yaml").is_file():
        lines.append(f"best trial: {sweep_dir / 'optimization_results.yaml'}")
    lines.append(f"report: python -m omniexp.report {sweep_dir}")
    return lines


_PENDING: SweepSummary | None = None


class SweepSummary(Callback):
    """``hydra.callbacks``: prints :func:`sweep_lines` when a ``-m`` sweep ends.

    Hydra skips ``on_multirun_end`` when a job failed (the sweeper raises its error), so
    ``omniexp.run.main`` calls :func:`finish_sweep` on every way out as well.
    """

    def __init__(self) -> None:
        self.sweep_dir: Path | None = None
        self.before: dict[Path, tuple[int | None, int | None]] = {}
        self.failed: set[Path] = set()

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        global _PENDING
        self.sweep_dir = Path(str(config.hydra.sweep.dir)).absolute()
        self.before = job_stamps(self.sweep_dir)
        _PENDING = self

    def on_job_end(self, config: DictConfig, job_return: JobReturn, **kwargs: Any) -> None:
        """Remembers a failed job run in this process (a refused ``skip_done`` job leaves its
        files as they were)."""
        if job_return.status == JobStatus.FAILED and job_return.hydra_cfg is not None:
            self.failed.add(Path(str(job_return.hydra_cfg.hydra.runtime.output_dir)).absolute())

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        self.report()

    def report(self) -> None:
        """Print the summary once."""
        global _PENDING
        if _PENDING is self:
            _PENDING = None
        if self.sweep_dir is None:
            return
        counts = count_jobs(self.before, job_stamps(self.sweep_dir), self.failed)
        print("\n".join(sweep_lines(self.sweep_dir, counts)), flush=True)
        self.sweep_dir = None


def finish_sweep() -> None:
    """Print the summary of a sweep that ended without Hydra's ``on_multirun_end`` (a failed
    job, an interrupt); nothing otherwise."""
    if _PENDING is not None:
        _PENDING.report()
