# ruff: noqa: E501 -- the case tables keep one case per line
"""Hostile inputs and faults, as tables: each row is a test, and docs/reliability.md is
generated from these tables plus the parametrisations of test_bad_input, test_startup,
test_config, test_report and test_resume (``python tests/test_reliability.py`` rewrites it; a
test checks it is up to date).

Every case expects one line naming the key, file or folder at fault, and nothing lost: a
refused launch leaves its run folder byte for byte as it was; a fault during a run keeps the
last complete checkpoint and every file already written.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from conftest import CONF, ROOT, TINY, run_cli
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

from omniexp import atomic
from omniexp.build import make_trainer
from omniexp.config import error_line, register_resolvers, validate
from omniexp.errors import CheckpointError, ConfigError, DiskFullError, RunDirError
from omniexp.run import train
from omniexp.rundir import RunLock, check_argv, check_launch, finished, unwritable_line
from omniexp.train.checkpoint import load_checkpoint, save_checkpoint

DOC = ROOT / "docs" / "reliability.md"
NOTHING_WRITTEN = "nothing written"
FOLDER_KEPT = "run folder unchanged"


@dataclass(frozen=True)
class Case:
    """One hostile input or fault: how it is given, what the user sees, what is kept."""

    id: str
    given: str
    sees: str
    kept: str


def compose_run(*overrides: str) -> DictConfig:
    register_resolvers()
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose(config_name="config", overrides=[*TINY, *overrides])


def snapshot(run_dir: Path) -> dict[str, bytes]:
    """Bytes of every file of a run folder, Hydra's own (``.hydra/``, the job log, rewritten
    by every launch) and the lock file aside."""
    return {
        str(p.relative_to(run_dir)): p.read_bytes()
        for p in sorted(run_dir.rglob("*"))
        if p.is_file() and ".hydra" not in p.parts and p.suffix not in (".log", ".lock")
    }


# -- config values: one line naming the key the user set ----------------------------------

CONFIG = [
    Case("seed-huge", "seed=1180591620717411303424", "seed: must be an integer in [0, 4294967295]", NOTHING_WRITTEN),
    Case("seed-2**32", "seed=4294967296", "seed: must be an integer in [0, 4294967295]", NOTHING_WRITTEN),
    Case("layout-seed-2**32", "env.obstacles.layout_seed=4294967296", "env.obstacles.layout_seed: must be an integer in [0, 4294967295]", NOTHING_WRITTEN),
    Case("threads-huge", "trainer.torch_threads=100000", "trainer.torch_threads: must be an integer in [1, ", NOTHING_WRITTEN),
    Case("threads-1024", "trainer.torch_threads=1024", "trainer.torch_threads: must be an integer in [1, ", NOTHING_WRITTEN),
    Case("buffer-1e12", "agent.buffer_size=1000000000000", "agent.buffer_size: 1000000000000 transitions need 44000000000000 bytes", NOTHING_WRITTEN),
    Case("buffer-td3-1e11", "agent=td3 agent.buffer_size=100000000000", "agent.buffer_size: 100000000000 transitions need", NOTHING_WRITTEN),
    Case("k6-text", "reward.terms.distance.k6=abc", "reward.terms.distance.k6: must be a number, got 'abc'", NOTHING_WRITTEN),
    Case("r1-text", "reward.terms.collision.value=abc", "reward.terms.collision.value: must be a number, got 'abc'", NOTHING_WRITTEN),
    Case("k6-negative", "reward.terms.distance.k6=-3", "reward.terms.distance.k6: must be >= 0, got -3", NOTHING_WRITTEN),
    Case("k4-negative", "reward.terms.orientation.k4=-1", "reward.terms.orientation.k4: must be >= 0, got -1", NOTHING_WRITTEN),
    Case("term-d0-negative", "reward.terms.target_region.d0=-1", "reward.terms.target_region.d0: must be > 0, got -1", NOTHING_WRITTEN),
    Case("position-tol", "termination=pose_reached termination.rules.pose_reached.position_tol=-5", "termination.rules.pose_reached.position_tol: must be > 0, got -5", NOTHING_WRITTEN),
    Case("orientation-tol", "termination=pose_reached termination.rules.pose_reached.orientation_tol_deg=0", "termination.rules.pose_reached.orientation_tol_deg: must be > 0, got 0", NOTHING_WRITTEN),
    Case("agent-os-system", "agent._target_=os.system", "agent._target_: 'os.system' is refused: Hydra does not instantiate targets that can run commands; name an omniexp class", NOTHING_WRITTEN),
    Case("agent-eval", "agent._target_=builtins.eval", "agent._target_: 'builtins.eval' is refused", NOTHING_WRITTEN),
    Case("td3-subprocess", "agent=td3 agent._target_=subprocess.run", "agent._target_: 'subprocess.run' is refused", NOTHING_WRITTEN),
    Case("term-os-system", "reward.terms.distance._target_=os.system", "reward.terms.distance._target_: 'os.system' is refused", NOTHING_WRITTEN),
]  # fmt: skip


@pytest.mark.parametrize("case", CONFIG, ids=[c.id for c in CONFIG])
def test_bad_config_value_names_the_key_in_one_complete_line(case: Case) -> None:
    with pytest.raises(ConfigError) as info:
        cfg = compose_run(*case.given.split())
        validate(cfg)
        make_trainer(cfg, "unused")
    line = error_line(info.value)
    assert line.startswith(case.sees), line
    assert "\n" not in line and not line.endswith((" allows", ":", "because"))


# -- run folders: refused in one line, the folder left as it was --------------------------


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished TINY run (every file a run writes), seed 0, written by ``train``."""
    run_dir = tmp_path_factory.mktemp("finished")
    metrics = train(compose_run(), run_dir)
    (run_dir / "status.json").write_text(json.dumps({"status": "ok", "error": None}))
    assert metrics["env_steps"] == 300
    return run_dir


def _only(name: str) -> Callable[[Path], None]:
    def keep(run_dir: Path) -> None:
        for path in sorted(run_dir.rglob("*"), reverse=True):
            rel = path.relative_to(run_dir).as_posix()
            if rel != name and not name.startswith(rel + "/"):
                shutil.rmtree(path) if path.is_dir() else path.unlink()

    return keep


FOLDER = [
    Case("relaunch-finished", "a finished run's folder, no resume/skip_done/overwrite", "hydra.run.dir: <dir> holds a run (status.json, metrics.json, checkpoints/last.pt, resolved_config.yaml); resume it with trainer.resume=true, skip it if finished with trainer.skip_done=true, replace it with trainer.overwrite=true, or choose another folder", FOLDER_KEPT),
    Case("relaunch-status-only", "a folder with only status.json", "hydra.run.dir: <dir> holds a run (status.json)", FOLDER_KEPT),
    Case("relaunch-metrics-only", "a folder with only metrics.json", "hydra.run.dir: <dir> holds a run (metrics.json)", FOLDER_KEPT),
    Case("relaunch-checkpoint-only", "a folder with only checkpoints/last.pt (a killed run)", "hydra.run.dir: <dir> holds a run (checkpoints/last.pt)", FOLDER_KEPT),
    Case("relaunch-config-only", "a folder with only resolved_config.yaml", "hydra.run.dir: <dir> holds a run (resolved_config.yaml)", FOLDER_KEPT),
    Case("resume-env-dt", "trainer.resume=true env.dt=0.2", "trainer.resume: <dir> was started with another config, env.dt: 0.1 -> 0.2", FOLDER_KEPT),
    Case("resume-k3", "trainer.resume=true reward.k3=99", "trainer.resume: <dir> was started with another config, reward.k3: 10.0 -> 99.0 (and 1 more)", FOLDER_KEPT),
    Case("resume-network", "trainer.resume=true network.actor_hidden=[8,8] env.obstacles.layout_seed=7", "trainer.resume: <dir> was started with another config, env.obstacles.layout_seed: 0 -> 7", FOLDER_KEPT),
    Case("resume-shorter", "trainer.resume=true trainer.total_steps=200", "trainer.resume: <dir> was started with another config, trainer.total_steps: 300 -> 200", FOLDER_KEPT),
    Case("resume-and-overwrite", "trainer.resume=true trainer.overwrite=true", "trainer.overwrite: cannot be combined with trainer.resume=true", FOLDER_KEPT),
    Case("multirun-relaunch", "a sweep job into a finished job's folder", "hydra.sweep.dir: <dir> holds a run (", FOLDER_KEPT),
]  # fmt: skip
_PREPARE: dict[str, Callable[[Path], None]] = {
    "relaunch-status-only": _only("status.json"),
    "relaunch-metrics-only": _only("metrics.json"),
    "relaunch-checkpoint-only": _only("checkpoints/last.pt"),
    "relaunch-config-only": _only("resolved_config.yaml"),
}


@pytest.mark.parametrize("case", FOLDER, ids=[c.id for c in FOLDER])
def test_launch_into_a_folder_holding_a_run_is_refused_and_changes_nothing(
    finished_run: Path, tmp_path: Path, case: Case
) -> None:
    run_dir = tmp_path / "run"
    shutil.copytree(finished_run, run_dir)
    _PREPARE.get(case.id, lambda _: None)(run_dir)
    overrides = case.given.split() if "=" in case.given else []
    before = snapshot(run_dir)
    with pytest.raises(RunDirError) as info:
        check_launch(compose_run(*overrides), run_dir, multirun=case.id.startswith("multirun"))
    assert str(info.value).startswith(case.sees.replace("<dir>", str(run_dir)))
    assert snapshot(run_dir) == before


def test_overwrite_clears_the_old_run_before_training(finished_run: Path, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    shutil.copytree(finished_run, run_dir)
    (run_dir / "notes.txt").write_text("mine")
    check_launch(compose_run("trainer.overwrite=true"), run_dir)
    assert sorted(p.name for p in run_dir.iterdir()) == ["notes.txt"]


def test_resume_with_a_larger_budget_is_allowed_and_recorded(
    finished_run: Path, tmp_path: Path
) -> None:
    run_dir = tmp_path / "run"
    shutil.copytree(finished_run, run_dir)
    cfg = compose_run("trainer.resume=true", "trainer.total_steps=450")
    check_launch(cfg, run_dir)
    assert finished(run_dir)
    assert train(cfg, run_dir)["env_steps"] == 450
    # the 300-step run's "ok" is not left standing while the extension trains (the task
    # writes the new outcome after train returns)
    assert json.loads((run_dir / "status.json").read_text())["status"] == "running"
    assert not finished(run_dir)
    [record] = json.loads((run_dir / "extensions.json").read_text())["extensions"]
    assert (record["from_total_steps"], record["to_total_steps"], record["at_step"]) == (
        300,
        450,
        300,
    )
    assert "total_steps: 450" in (run_dir / "resolved_config.yaml").read_text()
    check_launch(cfg, run_dir)  # resuming the extended run with its own config is fine


def test_resume_may_add_the_target_actor_as_a_candidate_and_records_it(
    finished_run: Path, tmp_path: Path
) -> None:
    """``trainer.candidate_actors`` selects among policies and never touches the training
    stream: a resume may change it (recorded); any other change is still refused."""
    run_dir = tmp_path / "run"
    shutil.copytree(finished_run, run_dir)
    both = "trainer.candidate_actors=[online,target]"
    with pytest.raises(RunDirError, match=r"another config, trainer\.eval_seed: 1 -> 5"):
        check_launch(compose_run("trainer.resume=true", both, "trainer.eval_seed=5"), run_dir)
    cfg = compose_run("trainer.resume=true", "trainer.total_steps=450", both)
    check_launch(cfg, run_dir)
    metrics = train(cfg, run_dir)
    assert metrics["last_target_test_episodes"] == metrics["test_episodes"]
    [record] = json.loads((run_dir / "extensions.json").read_text())["extensions"]
    assert record["changed"] == {"trainer.candidate_actors": [["online"], ["online", "target"]]}
    assert (record["from_total_steps"], record["to_total_steps"]) == (300, 450)
    check_launch(cfg, run_dir)  # the recorded config is the new one


def test_a_run_whose_config_has_a_retired_ablation_label_still_resumes() -> None:
    """Ablation runs stored ``ablation.change`` before the report computed the labels."""
    from omniexp.rundir import resume_differences

    current = {"ablation": {"step": 3, "name": "a3_shaped"}, "seed": 0}
    stored = {"ablation": {"step": 3, "name": "a3_shaped", "change": "reward=shaped"}, "seed": 0}
    assert resume_differences(stored, current) == []
    assert resume_differences({**stored, "seed": 1}, current) == ["seed: 1 -> 0"]


def test_resume_into_an_empty_folder_says_there_is_nothing_to_resume(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    check_launch(compose_run("trainer.resume=true"), tmp_path / "typo")
    assert capsys.readouterr().err == (
        f"warning: nothing to resume in {tmp_path / 'typo'}; starting from step 0\n"
    )


def test_refused_resume_leaves_layout_json_alone(finished_run: Path, tmp_path: Path) -> None:
    """``train`` itself (no task checks): a checkpoint that does not fit is refused before
    any file is written."""
    run_dir = tmp_path / "run"
    shutil.copytree(finished_run, run_dir)
    before = snapshot(run_dir)
    cfg = compose_run(
        "trainer.resume=true", "network.actor_hidden=[8,8]", "env.obstacles.layout_seed=7"
    )
    with pytest.raises(CheckpointError, match="does not fit"):
        train(cfg, run_dir)
    assert snapshot(run_dir) == before


# -- the command line: lock, empty folder, read-only folder, NaN checkpoint ---------------

CLI = [
    Case("second-launch", "a second launch into a folder a running job holds", "error: hydra.run.dir: <dir> is in use by another run (pid <pid>); wait for it to end or choose another folder", FOLDER_KEPT),
    Case("empty-run-dir", "hydra.run.dir=", "error: hydra.run.dir: must not be empty (the run's files would go into the current directory); give a folder", "nothing written (not even .hydra/ in the current directory)"),
    Case("empty-sweep-dir", "-m hydra.sweep.dir= seed=0,1", "error: hydra.sweep.dir: must not be empty", "nothing written (not even .hydra/ in the current directory)"),
    Case("relaunch-cli", "the issue's re-launch into a finished run with another config", "error: hydra.run.dir: <dir> holds a run (", FOLDER_KEPT),
    Case("resume-changed-cli", "trainer.resume=true env.dt=0.2 reward.k3=99 (the issue's)", "error: trainer.resume: <dir> was started with another config, env.dt: 0.1 -> 0.2 (and 2 more)", FOLDER_KEPT),
    Case("nan-checkpoint", "trainer.resume=true into a finished run whose checkpoint holds NaN weights", "error: checkpoint <dir>/checkpoints/last.pt: non-finite values in agent.actor.net.0.weight", "run folder unchanged (status.json still ok)"),
]  # fmt: skip


def _cli_case(case: Case, finished_run: Path, tmp_path: Path) -> tuple[list[str], Path]:
    run_dir = tmp_path / "run"
    if case.id in ("relaunch-cli", "resume-changed-cli", "nan-checkpoint", "second-launch"):
        shutil.copytree(finished_run, run_dir)
    if case.id == "relaunch-cli":
        return [
            *TINY,
            "trainer.total_steps=5000",
            "reward.k3=50",
            f"hydra.run.dir={run_dir}",
        ], run_dir
    if case.id == "resume-changed-cli":
        return [
            *TINY,
            "trainer.resume=true",
            "env.dt=0.2",
            "reward.k3=99",
            f"hydra.run.dir={run_dir}",
        ], run_dir
    if case.id == "nan-checkpoint":
        ckpt = run_dir / "checkpoints" / "last.pt"
        state = torch.load(ckpt, map_location="cpu", weights_only=False)
        next(iter(state["agent"]["actor"].values())).fill_(float("nan"))
        torch.save(state, ckpt)
        return [*TINY, "trainer.resume=true", f"hydra.run.dir={run_dir}"], run_dir
    if case.id == "empty-run-dir":
        return [*TINY, "hydra.run.dir="], tmp_path
    if case.id == "empty-sweep-dir":
        return ["-m", *TINY, "hydra.sweep.dir=", "seed=0,1"], tmp_path
    return [*TINY, f"hydra.run.dir={run_dir}"], run_dir  # second-launch


@pytest.mark.parametrize("case", CLI, ids=[c.id for c in CLI])
def test_command_line_refusals_are_one_line_and_lose_nothing(
    finished_run: Path, tmp_path: Path, case: Case
) -> None:
    args, run_dir = _cli_case(case, finished_run, tmp_path)
    lock = RunLock(run_dir).acquire() if case.id == "second-launch" else None
    before = snapshot(run_dir) if run_dir != tmp_path else {}
    try:
        proc = run_cli(*args, cwd=tmp_path)
    finally:
        if lock is not None:
            lock.release()
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    want = case.sees.replace("<dir>", str(run_dir)).replace("<pid>", str(os.getpid()))
    assert lines[0].startswith(want), lines[0]
    if run_dir == tmp_path:
        assert not list(tmp_path.iterdir())  # nothing in the current directory
    else:
        assert snapshot(run_dir) == before


def test_read_only_run_folder_names_the_folder() -> None:
    """What Hydra raises when the job's log cannot be opened in the run folder."""
    folder = Path("/data/runs/ro")
    try:
        try:
            raise OSError(errno.EROFS, "Read-only file system", str(folder / "omniexp.log"))
        except OSError as exc:
            raise ValueError("Unable to configure handler 'file'") from exc
    except ValueError as exc:
        line = unwritable_line(exc)
    assert (
        line
        == f"run folder {folder}: cannot write there (read-only file system); choose another folder"
    )
    assert unwritable_line(ValueError("something else")) is None


def test_read_only_run_folder_through_main(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """``python -m omniexp.run`` in-process, with the file system refusing the job's log."""
    import logging

    from omniexp.run import main

    def refuse(self: logging.FileHandler, filename: str, *args: Any, **kwargs: Any) -> None:
        raise OSError(errno.EROFS, "Read-only file system", filename)

    monkeypatch.setattr(logging.FileHandler, "__init__", refuse)
    monkeypatch.setattr(sys, "argv", ["omniexp.run", *TINY, f"hydra.run.dir={tmp_path / 'ro'}"])
    monkeypatch.setenv("HYDRA_FULL_ERROR", "0")
    loggers = [logging.getLogger(name) for name in ("", "hydra")]
    saved = [(lg, lg.handlers[:], lg.level) for lg in loggers]
    try:
        with pytest.raises(SystemExit) as info:
            main()
    finally:  # Hydra configured logging in this process: put pytest's back
        for lg, handlers, level in saved:
            lg.handlers[:] = handlers
            lg.setLevel(level)
    assert info.value.code == 2
    assert capsys.readouterr().err == (
        f"error: run folder {tmp_path / 'ro'}: cannot write there (read-only file system); "
        "choose another folder\n"
    )


def test_empty_run_dir_argument_is_refused_before_hydra_starts() -> None:
    with pytest.raises(RunDirError, match=r"hydra\.run\.dir: must not be empty"):
        check_argv(["seed=1", "hydra.run.dir="])
    check_argv(["hydra.run.dir=runs/a"])


# -- faults during a run: the disk fills up, a signal arrives ------------------------------

FAULTS = [
    Case("enospc-checkpoint", "torch.save raises OSError(ENOSPC) during a checkpoint", "no space left on device: <dir>/checkpoints/last.pt", "previous checkpoint intact, no temp file left"),
    Case("torch-pos-checkpoint", "torch.save raises torch's 'unexpected pos' on a full disk", "no space left on device: <dir>/checkpoints/last.pt", "previous checkpoint intact, no temp file left"),
    Case("enospc-metrics", "fsync fails with ENOSPC writing metrics.json", "no space left on device: <dir>/metrics.json", "previous metrics.json intact, no temp file left"),
    Case("enospc-evaluations", "fsync fails with ENOSPC writing evaluations.jsonl", "no space left on device: <dir>/evaluations.jsonl", "previous evaluations.jsonl intact, no temp file left"),
    Case("enospc-final-path", "fsync fails with ENOSPC writing final_path.npy", "no space left on device: <dir>/final_path.npy", "previous final_path.npy intact, no temp file left"),
]  # fmt: skip


@pytest.mark.parametrize("case", FAULTS, ids=[c.id for c in FAULTS])
def test_full_disk_names_the_file_and_keeps_the_previous_one(
    finished_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, case: Case
) -> None:
    run_dir = tmp_path / "run"
    shutil.copytree(finished_run, run_dir)
    name = case.sees.rsplit("/", 1)[1]
    target = run_dir / ("checkpoints/last.pt" if name == "last.pt" else name)
    before = target.read_bytes()
    if case.id == "enospc-checkpoint":
        monkeypatch.setattr(torch, "save", _raise(OSError(errno.ENOSPC, "No space left on device")))
    elif case.id == "torch-pos-checkpoint":
        text = "[enforce fail at inline_container.cc:672] . unexpected pos 64 vs 0"
        monkeypatch.setattr(torch, "save", _raise(RuntimeError(text)))
        monkeypatch.setattr(shutil, "disk_usage", lambda _: shutil._ntuple_diskusage(1, 1, 0))  # type: ignore[attr-defined]
    else:
        monkeypatch.setattr(os, "fsync", _raise(OSError(errno.ENOSPC, "No space left on device")))
    with pytest.raises(DiskFullError) as info:
        if name == "last.pt":
            save_checkpoint({"format": 2}, target)
        elif name == "metrics.json":
            atomic.write_json(target, {"x": 1})
        elif name == "evaluations.jsonl":
            atomic.write_jsonl(target, [{"step": 1}])
        else:
            atomic.write_npy(target, np.zeros((2, 3)))
    assert str(info.value) == case.sees.replace("<dir>", str(run_dir))
    assert target.read_bytes() == before
    assert not [p for p in target.parent.iterdir() if p.name.endswith(".tmp")]


def _raise(exc: BaseException) -> Callable[..., None]:
    def fail(*args: Any, **kwargs: Any) -> None:
        raise exc

    return fail


def test_nan_checkpoint_is_refused_by_name(finished_run: Path, tmp_path: Path) -> None:
    ckpt = tmp_path / "last.pt"
    state = torch.load(finished_run / "checkpoints" / "last.pt", weights_only=False)
    state["agent"]["critic"] = {k: v * float("nan") for k, v in state["agent"]["critic"].items()}
    torch.save(state, ckpt)
    with pytest.raises(
        CheckpointError, match=rf"checkpoint {ckpt}: non-finite values in agent\.critic\."
    ):
        load_checkpoint(ckpt)


#: (signal, step at which it arrives): the run stops there with a checkpoint of that step.
SIGNAL_POINTS = [
    (signal.SIGINT, 50, "Ctrl-C before learning starts and before the first evaluation"),
    (signal.SIGTERM, 160, "SIGTERM mid-episode, after the first evaluation"),
    (signal.SIGINT, 299, "Ctrl-C one step before the end"),
]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = tmp_path_factory.mktemp("uninterrupted")
    train(compose_run(), run_dir)
    return run_dir


@pytest.mark.parametrize(("signum", "at"), [p[:2] for p in SIGNAL_POINTS])
def test_a_signal_checkpoints_at_a_step_boundary_and_the_run_resumes_exactly(
    uninterrupted: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, signum: int, at: int
) -> None:
    from omniexp.errors import TrainingInterrupted
    from omniexp.train.trainer import Trainer

    select = Trainer.select_action

    def signal_at(self: Trainer) -> np.ndarray:
        if self.step == at - 1:  # the signal arrives during step `at`
            os.kill(os.getpid(), signum)
        return select(self)

    monkeypatch.setattr(Trainer, "select_action", signal_at)
    run_dir = tmp_path / "cut"
    with pytest.raises(TrainingInterrupted) as info:
        train(compose_run(), run_dir)
    monkeypatch.setattr(Trainer, "select_action", select)
    assert (info.value.signum, info.value.step) == (signum, at)
    assert load_checkpoint(run_dir / "checkpoints" / "last.pt")["step"] == at
    assert signal.getsignal(signum) is not None  # handlers restored
    train(compose_run("trainer.resume=true"), run_dir)
    assert stable_metrics(run_dir) == stable_metrics(uninterrupted)
    evaluations = (run_dir / "evaluations.jsonl").read_text()
    assert evaluations == (uninterrupted / "evaluations.jsonl").read_text()


def stable_metrics(run_dir: Path) -> dict[str, Any]:
    """metrics.json without what measures the machine or the process."""
    unstable = {"wall_time_s", "steps_per_second", "code_version", "resumed"}
    data = json.loads((run_dir / "metrics.json").read_text())
    return {k: v for k, v in data.items() if k not in unstable}


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_to_the_command_one_line_status_interrupted_and_exit_code(
    tmp_path: Path, signum: int, code: int
) -> None:
    run_dir = tmp_path / "run"
    args = [*TINY, "trainer.total_steps=200000", "trainer.checkpoint_interval=100"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "omniexp.run", *args, f"hydra.run.dir={run_dir}"],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "HYDRA_FULL_ERROR": "0"},
    )
    deadline = time.monotonic() + 120
    while not (run_dir / "checkpoints" / "last.pt").exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == code, err
    [line] = err.strip().splitlines()
    step = int(line.split("interrupted at step ")[1].split(";")[0])
    assert line.startswith(
        f"interrupted at step {step}; checkpoint at {run_dir}/checkpoints/last.pt; resume with: python -m omniexp.run "
    )
    assert line.endswith(f"trainer.resume=true hydra.run.dir={run_dir}")
    status = json.loads((run_dir / "status.json").read_text())
    assert status["status"] == "interrupted" and status["error"] == line
    assert load_checkpoint(run_dir / "checkpoints" / "last.pt")["step"] == step
    assert not (run_dir / ".omniexp.lock").exists()  # released


# -- the report over a sweep with damaged runs ---------------------------------------------

REPORT = [
    Case("garbage-overrides", ".hydra/overrides.yaml holds '{[: not yaml'", ".hydra/overrides.yaml: ", "the other runs reported; the damaged one listed with file and reason"),
    Case("overrides-not-list", ".hydra/overrides.yaml holds a mapping", ".hydra/overrides.yaml: not a list of overrides", "the other runs reported; the damaged one listed"),
    Case("empty-final-path", "final_path.npy is empty (0 bytes)", "final_path.npy: unreadable (", "the other runs reported; the damaged one listed"),
    Case("final-path-shape", "final_path.npy holds a (4,) array", "final_path.npy: must hold (T+1, 3) poses, got shape (4,)", "the other runs reported; the damaged one listed"),
    Case("truncated-evaluations", "evaluations.jsonl cut mid-line", "evaluations.jsonl: line 2 is not JSON (truncated?)", "the other runs reported; the damaged one listed"),
    Case("evaluation-without-step", "evaluations.jsonl line without a step", "evaluations.jsonl: line 1 is not an evaluation with a step", "the other runs reported; the damaged one listed"),
    Case("success-yes", 'metrics.json with "success": "yes"', "metrics.json: success must be a number or boolean, got 'yes'", "the other runs reported; the damaged one listed"),
    Case("error-text", 'metrics.json with "final_position_error": "small"', "metrics.json: final_position_error must be a number or boolean, got 'small'", "the other runs reported; the damaged one listed"),
    Case("garbage-config", ".hydra/config.yaml holds '{[: not yaml'", ".hydra/config.yaml: ", "the other runs reported; the damaged one listed"),
    Case("out-under-a-file", "--out <a path under a regular file>", "error: --out: cannot write ", "nothing written"),
    Case("out-read-only", "--out <a folder on a read-only file system>", "error: --out: cannot write ", "nothing written"),
]  # fmt: skip


def _damage(case: Case, run_dir: Path) -> None:
    hydra = run_dir / ".hydra"
    if case.id == "garbage-overrides":
        (hydra / "overrides.yaml").write_text("{[: not yaml")
    elif case.id == "overrides-not-list":
        (hydra / "overrides.yaml").write_text("a: 1\n")
    elif case.id == "empty-final-path":
        (run_dir / "final_path.npy").write_bytes(b"")
    elif case.id == "final-path-shape":
        np.save(run_dir / "final_path.npy", np.zeros(4))
    elif case.id == "truncated-evaluations":
        text = (run_dir / "evaluations.jsonl").read_text()
        (run_dir / "evaluations.jsonl").write_text(text[: len(text) - 10])
    elif case.id == "evaluation-without-step":
        (run_dir / "evaluations.jsonl").write_text('{"final_position_error": 1.0}\n')
    elif case.id in ("success-yes", "error-text"):
        key, value = (
            ("success", "yes") if case.id == "success-yes" else ("final_position_error", "small")
        )
        data = json.loads((run_dir / "metrics.json").read_text())
        (run_dir / "metrics.json").write_text(json.dumps({**data, key: value}))
    elif case.id == "garbage-config":
        (hydra / "config.yaml").write_text("{[: not yaml")


@pytest.mark.parametrize("case", REPORT, ids=[c.id for c in REPORT])
def test_report_lists_a_damaged_run_and_reports_the_rest(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    case: Case,
) -> None:
    from test_report import fake_sweep

    from omniexp.report import main

    sweep = fake_sweep.__wrapped__(tmp_path)  # type: ignore[attr-defined]
    if case.id.startswith("out-"):
        if case.id == "out-under-a-file":
            (tmp_path / "file").write_text("")
            out = tmp_path / "file" / "report"
        else:
            out = tmp_path / "ro"
            monkeypatch.setattr(
                Path, "mkdir", _raise(OSError(errno.EROFS, "Read-only file system", str(out)))
            )
        assert main([str(sweep), "--out", str(out), "--no-plots"]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"{case.sees}{out}") and err.count("\n") == 1, err
        return
    victim = sweep / "reward.k3=5,trainer.total_steps=300" / "seed=1"
    _damage(case, victim)
    assert main([str(sweep), "--out", str(tmp_path / "rep"), "--no-plots"]) == 0
    text = (tmp_path / "rep" / "summary.md").read_text()
    assert "8 runs (5 ok, 1 failed, 1 missing, 1 damaged) in 2 configurations" in text
    assert "### Damaged runs (1)" in text
    row = next(
        line for line in text.splitlines() if "seed=1" in line and "k3=5" in line and "|" in line
    )
    assert case.sees in row, row


# -- docs/reliability.md: generated from the tables ----------------------------------------


def _rows() -> dict[str, list[Case]]:
    """Every hostile input and fault the tests try, by where it is tried."""
    import test_bad_input
    import test_config
    import test_report
    import test_startup

    del test_report  # its bad-input table is inline; counted through REPORT's sibling below
    bad_input = [
        Case(o, f"`{o}`", f"error: {e}", "nothing written (no status, metrics or checkpoint)")
        for o, e in test_bad_input.BAD
    ]
    startup = [
        Case(o, f"`{o}`", f"error: {e}", "nothing written; torch never imported")
        for o, e in test_startup.BAD
    ]
    schema = [
        Case(o, f"`{o}`", f"error: {k}: ...", NOTHING_WRITTEN) for o, k in test_config.SCHEMA_ERRORS
    ]
    values = [
        Case(o, f"`{o}`", f"error: {k}: must be ...", NOTHING_WRITTEN)
        for o, k in test_config.VALUE_ERRORS
    ]
    return {
        "Command-line values (tests/test_bad_input.py, one subprocess each)": bad_input,
        "Start-up cost of a bad value (tests/test_startup.py)": startup,
        "Types and unknown keys (tests/test_config.py, schemas)": schema,
        "Value ranges (tests/test_config.py, validate)": values,
        "Values checked while building (tests/test_reliability.py)": CONFIG,
        "Run folders (tests/test_reliability.py, in-process)": FOLDER,
        "Run folders and checkpoints from the command line (tests/test_reliability.py)": CLI,
        "Full disk (tests/test_reliability.py)": FAULTS,
        "The report over damaged runs (tests/test_reliability.py)": REPORT,
    }


def _kill_points() -> list[tuple[str, str]]:
    import test_resume

    points = [
        (f"SIGKILL-equivalent after the checkpoint at step {k} (eval_interval={e})", w)
        for e, k, w in test_resume.KILL_POINTS
    ]
    points.append(
        (
            "SIGKILL of the real command once its events outrun its checkpoint",
            "test_killed_and_resumed_run_equals_an_uninterrupted_one",
        )
    )
    points += [(f"{signal.Signals(s).name} during step {at}", w) for s, at, w in SIGNAL_POINTS]
    points += [
        ("SIGINT to the command (exit 130)", "one line, status interrupted"),
        ("SIGTERM to the command (exit 143)", "one line, status interrupted"),
    ]
    return points


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def reliability_markdown() -> str:
    """docs/reliability.md, from the tables of the tests."""
    sections = _rows()
    cases = [c for rows in sections.values() for c in rows]
    points = _kill_points()
    lines = [
        "# Reliability: hostile inputs and faults",
        "",
        "Generated by `python tests/test_reliability.py` from the tests' parametrisations;",
        "`tests/test_reliability.py::test_reliability_doc_is_up_to_date` fails when it is stale.",
        "Each row is a test: the suite passes only if the user sees that line (one line, exit 2",
        "for user errors) and nothing listed as kept is lost.",
        "",
        f"- **Cases tried: {len(cases)}; clean (one line, nothing lost): {len(cases)} / {len(cases)}.**",
        f"- **Kill points survived: {len(points)} / {len(points)}** (the resumed run ends as if never stopped).",
        "",
        "Behaviour chosen where the issue left a choice:",
        "",
        "- A folder holding a run (any of `status.json`, `metrics.json`, `checkpoints/last.pt`,",
        "  `resolved_config.yaml`) is refused unless the launch says `trainer.resume=true`,",
        "  `trainer.skip_done=true` or `trainer.overwrite=true` (which deletes the old run's files,",
        "  `.hydra/` and the job log aside, before training).",
        "- A resume must use the config the run started with (`resolved_config.yaml`; runtime",
        "  keys such as `trainer.progress` and `trainer.torch_threads` aside). Only",
        "  `trainer.total_steps` may grow and `trainer.candidate_actors` (selection only) change:",
        "  the new values are written into `resolved_config.yaml` and each extension appended to",
        "  `extensions.json` (`from_total_steps`, `to_total_steps`, `at_step`, `time`, and",
        "  `changed` for a changed selection key). A finished run so extended says `running` in",
        "  `status.json` until it ends (`ok`, `interrupted` or `failed` again).",
        "- `trainer.resume=true` into a folder without a checkpoint warns `nothing to resume in",
        "  <dir>; starting from step 0` and trains: re-launching a whole sweep with resume is then",
        "  safe for jobs that never started.",
        "- One process per run folder: an `flock` on `<run dir>/.omniexp.lock` (holding the pid),",
        "  dropped by the kernel however the holder ends, so never stale; POSIX only. Population",
        "  members each hold their own folder's lock.",
        "- Ctrl-C or SIGTERM during training: the step finishes, a checkpoint is written, status",
        "  `interrupted`, exit 130 / 143. A second signal stops at once (the last complete",
        "  checkpoint stays). Before training starts Ctrl-C exits 130 with status `interrupted`;",
        "  SIGTERM there ends the process at once (nothing to lose yet).",
        "- `agent.buffer_size` may use at most half the physical memory (a checkpoint holds a copy",
        "  of the buffer); `trainer.torch_threads` at most 4 x the CPU count; seeds [0, 2**32-1].",
        "",
    ]
    for title, rows in sections.items():
        lines += [
            f"## {title} ({len(rows)})",
            "",
            "| case | input or fault | the user sees | kept |",
            "|---|---|---|---|",
        ]
        lines += [
            f"| {_cell(c.id)} | {_cell(c.given)} | `{_cell(c.sees)}` | {_cell(c.kept)} |"
            for c in rows
        ]
        lines.append("")
    lines += [
        f"## Kill points ({len(points)})",
        "",
        "| kill point | where / checked |",
        "|---|---|",
    ]
    lines += [f"| {_cell(p)} | {_cell(w)} |" for p, w in points]
    return "\n".join(lines) + "\n"


def test_reliability_doc_is_up_to_date() -> None:
    assert DOC.read_text() == reliability_markdown(), "run: python tests/test_reliability.py"
    assert sum(len(rows) for rows in _rows().values()) >= 100


if __name__ == "__main__":
    DOC.write_text(reliability_markdown())
    print(f"wrote {DOC}")
