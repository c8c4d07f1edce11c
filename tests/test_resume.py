"""Kill-and-resume equality, resuming a finished run, corrupt checkpoints, divergence."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from conftest import CONF, run_cli
from hydra import compose, initialize_config_dir
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
from tensorboard.backend.event_processing.event_file_loader import EventFileLoader

from omniexp.config import register_resolvers
from omniexp.run import train
from omniexp.train.checkpoint import CheckpointError, load_checkpoint

#: Long enough to kill mid-run; the ring buffer (700) wraps; checkpoints fall mid-episode;
#: evaluations (with their large image events) fall between checkpoints.
RUN = [
    "trainer.total_steps=1000",
    "agent.learning_starts=100",
    "agent.buffer_size=700",
    "trainer.eval_interval=150",
    "trainer.checkpoint_interval=200",
    "trainer.log_interval=50",
    "trainer.progress=false",
    "trainer.eval_images=true",
    "env.max_episode_steps=120",
]

#: Values that measure the machine or the process, not the learning.
UNSTABLE = {"wall_time_s", "steps_per_second", "code_version", "resumed"}
UNSTABLE_TAGS = {"charts/sps", "hparam/wall_time_s", "hparam/steps_per_second", "hparam/resumed"}


def in_process(run_dir: Path, *overrides: str) -> dict[str, Any]:
    """``omniexp.run.train`` in this process, with ``RUN`` plus ``overrides``."""
    register_resolvers()
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(config_name="config", overrides=[*RUN, *overrides])
    run_dir.mkdir(parents=True, exist_ok=True)
    return train(cfg, run_dir)


def read_metrics(run_dir: Path) -> dict[str, Any]:
    data = json.loads((run_dir / "metrics.json").read_text())
    return {k: v for k, v in data.items() if k not in UNSTABLE}


def scalars(run_dir: Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar tag's (step, value) list as TensorBoard shows it (after purges)."""
    acc = EventAccumulator(str(run_dir / "tb"), size_guidance={"scalars": 0, "images": 0})
    acc.Reload()
    out = {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}
    out["images:eval/trajectory"] = [(e.step, 0.0) for e in acc.Images("eval/trajectory")]
    return out


def checkpoint_step(path: Path) -> int:
    try:
        return int(torch.load(path, map_location="cpu", weights_only=False)["step"])
    except (OSError, RuntimeError, EOFError, KeyError):
        return -1


def last_event_step(run_dir: Path) -> int:
    """The largest step of any summary in the run's event files (as far as they are on disk)."""
    steps = [
        e.step
        for path in (run_dir / "tb").glob("events.out.tfevents.*")
        for e in EventFileLoader(str(path)).Load()
        if e.HasField("summary")
    ]
    return max(steps, default=-1)


def kill_past_checkpoint(proc: subprocess.Popen[bytes], run_dir: Path) -> tuple[int, int]:
    """SIGKILL ``proc`` once its event files hold steps its last checkpoint does not cover,
    i.e. steps the resumed run must redo (and TensorBoard hide). Checked again with the
    process stopped, so that no checkpoint lands between the check and the kill.
    Returns (checkpoint step, last event step)."""
    ckpt = run_dir / "checkpoints" / "last.pt"
    deadline = time.monotonic() + 240
    try:
        while proc.poll() is None and time.monotonic() < deadline:
            if 0 < checkpoint_step(ckpt) < last_event_step(run_dir):
                proc.send_signal(signal.SIGSTOP)
                step, logged = checkpoint_step(ckpt), last_event_step(run_dir)
                if 0 < step < logged:
                    return step, logged
                proc.send_signal(signal.SIGCONT)
            time.sleep(0.01)
        pytest.fail(f"run ended (rc {proc.poll()}) before it could be killed past a checkpoint")
    finally:
        proc.kill()
        proc.wait(timeout=30)


def snapshot(run_dir: Path) -> dict[str, bytes]:
    """Bytes of the run's files except Hydra's own (rewritten by every invocation)."""
    return {
        str(p.relative_to(run_dir)): p.read_bytes()
        for p in sorted(run_dir.rglob("*"))
        if p.is_file() and ".hydra" not in p.parts and p.suffix != ".log"
    }


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An uninterrupted run with ``RUN`` and seed 0."""
    run_dir = tmp_path_factory.mktemp("reference")
    in_process(run_dir)
    return run_dir


@pytest.mark.slow
def test_killed_and_resumed_run_equals_an_uninterrupted_one(
    reference: Path, tmp_path: Path
) -> None:
    run_dir = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "omniexp.run", *RUN, f"hydra.run.dir={run_dir}"],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "HYDRA_FULL_ERROR": "0"},
    )
    step, logged = kill_past_checkpoint(proc, run_dir)
    assert proc.returncode == -signal.SIGKILL
    assert not (run_dir / "metrics.json").exists()
    assert 0 < step < logged < 1000

    resumed = run_cli(*RUN, "trainer.resume=true", f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert json.loads((run_dir / "metrics.json").read_text())["resumed"] is True
    assert checkpoint_step(run_dir / "checkpoints" / "last.pt") == 1000

    assert read_metrics(run_dir) == read_metrics(reference)
    assert (run_dir / "evaluations.jsonl").read_text() == (
        reference / "evaluations.jsonl"
    ).read_text()
    np.testing.assert_array_equal(
        np.load(run_dir / "final_path.npy"), np.load(reference / "final_path.npy")
    )
    got, want = scalars(run_dir), scalars(reference)
    assert set(got) == set(want)
    for tag, points in got.items():
        steps = [s for s, _ in points]
        assert steps == sorted(set(steps)), f"{tag}: duplicated or unordered steps"
        if tag in UNSTABLE_TAGS:
            assert steps == [s for s, _ in want[tag]], tag
        else:
            assert points == want[tag], tag


@pytest.mark.slow
def test_resuming_a_finished_run_changes_nothing(reference: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "done"
    shutil.copytree(reference, run_dir)
    before = scalars(run_dir)
    in_process(run_dir, "trainer.resume=true")
    assert read_metrics(run_dir) == read_metrics(reference)
    assert (run_dir / "evaluations.jsonl").read_text() == (
        reference / "evaluations.jsonl"
    ).read_text()
    assert scalars(run_dir) == before  # nothing logged twice


@pytest.mark.slow
def test_corrupt_checkpoint_one_line_error_and_run_dir_kept(
    reference: Path, tmp_path: Path
) -> None:
    run_dir = tmp_path / "corrupt"
    shutil.copytree(reference, run_dir)
    ckpt = run_dir / "checkpoints" / "last.pt"
    os.truncate(ckpt, ckpt.stat().st_size // 2)
    before = snapshot(run_dir)
    proc = run_cli(*RUN, "trainer.resume=true", f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"error: checkpoint {ckpt}: unreadable")
    assert snapshot(run_dir) == before  # metrics, events, evaluations, the checkpoint itself


class _RunsCode:
    """Unpickling this calls ``Path.touch(target)``: what a crafted checkpoint could do."""

    def __init__(self, target: Path) -> None:
        self.target = target

    def __reduce__(self) -> tuple[object, tuple[Path]]:
        return (Path.touch, (self.target,))


def test_a_checkpoint_that_would_run_code_is_refused(tmp_path: Path) -> None:
    ckpt, target = tmp_path / "crafted.pt", tmp_path / "pwned"
    torch.save({"format": 1, "payload": _RunsCode(target)}, ckpt)
    with pytest.raises(CheckpointError, match=r"crafted\.pt: unreadable"):
        load_checkpoint(ckpt)
    assert not target.exists()


@pytest.mark.slow
def test_checkpoint_of_another_config_is_refused(reference: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "other"
    shutil.copytree(reference, run_dir)
    with pytest.raises(CheckpointError, match=r"last\.pt: does not fit this run's config"):
        in_process(run_dir, "trainer.resume=true", "network.actor_hidden=[8,8]")


@pytest.mark.slow
def test_divergence_fails_the_run_and_keeps_the_last_good_checkpoint(tmp_path: Path) -> None:
    run_dir = tmp_path / "diverge"
    proc = run_cli(
        "trainer.total_steps=300",
        "agent.learning_starts=100",
        "trainer.checkpoint_interval=50",
        "trainer.eval_interval=0",
        "trainer.progress=false",
        "trainer.eval_images=false",
        "agent.critic_lr=1e30",  # Adam steps ~lr: Q explodes within a few updates
        f"hydra.run.dir={run_dir}",
        cwd=tmp_path,
    )
    assert proc.returncode == 1
    [line] = proc.stderr.strip().splitlines()
    assert "non-finite" in line and "last good checkpoint kept" in line
    status = json.loads((run_dir / "status.json").read_text())
    assert status["status"] == "failed" and "non-finite" in status["error"]
    assert not (run_dir / "metrics.json").exists()
    state = torch.load(run_dir / "checkpoints" / "last.pt", map_location="cpu", weights_only=False)
    assert state["step"] == 100  # the last checkpoint before learning started
    for net in ("actor", "critic", "actor_target", "critic_target"):
        assert all(torch.isfinite(v).all() for v in state["agent"][net].values()), net


class _Killed(Exception):
    """Stands for a SIGKILL right after a checkpoint was written."""


#: (trainer.eval_interval, step after whose checkpoint the run dies, where that is).
KILL_POINTS = [
    ("150", 50, "before learning starts and before the first evaluation (empty path)"),
    ("150", 100, "learning, no evaluation yet"),
    ("150", 400, "between evaluations"),
    ("150", 950, "after the last periodic evaluation (900), before the final one"),
    ("0", 500, "no periodic evaluations at all"),
]


@pytest.mark.slow
@pytest.mark.parametrize(("eval_interval", "kill_at"), [k[:2] for k in KILL_POINTS])
def test_resume_from_a_checkpoint_at_any_point_of_the_run(
    reference: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    eval_interval: str,
    kill_at: int,
) -> None:
    """A run killed just after any of its checkpoints resumes and ends as if never stopped."""
    from omniexp.train.trainer import Trainer

    overrides = [f"trainer.eval_interval={eval_interval}", "trainer.checkpoint_interval=50"]
    if eval_interval == "150":
        want = reference
    else:
        want = tmp_path / "uninterrupted"
        in_process(want, *overrides)
    save = Trainer.save

    def save_then_die(self: Trainer, logger: Any = None) -> None:
        save(self, logger)
        if self.step == kill_at:
            raise _Killed

    monkeypatch.setattr(Trainer, "save", save_then_die)
    run_dir = tmp_path / "cut"
    with pytest.raises(_Killed):
        in_process(run_dir, *overrides)
    monkeypatch.setattr(Trainer, "save", save)
    assert checkpoint_step(run_dir / "checkpoints" / "last.pt") == kill_at
    assert not (run_dir / "metrics.json").exists()
    in_process(run_dir, *overrides, "trainer.resume=true")
    assert read_metrics(run_dir) == read_metrics(want)
    assert (run_dir / "evaluations.jsonl").read_text() == (want / "evaluations.jsonl").read_text()
