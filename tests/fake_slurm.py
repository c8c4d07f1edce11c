"""A stand-in for SLURM's ``sbatch``, ``srun``, ``sacct``, ``squeue`` and ``scancel`` on one
machine, for running a real submission (submitit, ``hydra/launcher=slurm``) without a cluster.

``install(bin_dir, state_dir)`` writes the commands into ``bin_dir`` (put it first on PATH).
``sbatch SCRIPT`` reads the script's ``#SBATCH`` lines, records them in
``state_dir/<job id>.json``, answers ``Submitted batch job <id>`` at once and leaves the job
PENDING; the first ``sacct`` / ``squeue`` about it starts the script in the background, once
per ``--array`` task, with the ``SLURM_*`` variables a job sees;
``srun`` runs its command with ``--output`` / ``--error`` patterns filled in; ``sacct`` reports
the tasks' states (PENDING, RUNNING, COMPLETED, FAILED, CANCELLED) from ``state_dir``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

COMMANDS = ("sbatch", "srun", "sacct", "squeue", "scancel")


def install(bin_dir: Path, state_dir: Path) -> None:
    """Write the fake commands into ``bin_dir``; their state goes to ``state_dir``."""
    bin_dir.mkdir(parents=True, exist_ok=True)
    state_dir.mkdir(parents=True, exist_ok=True)
    for name in COMMANDS:
        path = bin_dir / name
        path.write_text(
            f'#!/bin/sh\nFAKE_SLURM_DIR={state_dir} exec {sys.executable} {__file__} {name} "$@"\n'
        )
        path.chmod(0o755)


def _state_dir() -> Path:
    return Path(os.environ["FAKE_SLURM_DIR"])


def _set_state(job: str, state: str) -> None:
    path = _state_dir() / f"{job}.state"
    path.with_suffix(".tmp").write_text(state)
    path.with_suffix(".tmp").replace(path)


def _next_id() -> int:
    counter = _state_dir() / "last_job_id"
    job_id = int(counter.read_text()) + 1 if counter.exists() else 1000
    counter.write_text(str(job_id))
    return job_id


def sbatch(args: list[str]) -> int:
    script = Path(args[-1])
    flags = dict(
        line.removeprefix("#SBATCH --").split("=", 1)
        for line in script.read_text().splitlines()
        if line.startswith("#SBATCH --") and "=" in line
    )
    job_id = _next_id()
    record = {"job_id": job_id, "script": str(script), **flags}
    (_state_dir() / f"{job_id}.json").write_text(json.dumps(record))
    tasks: list[int | None] = [None]
    if "array" in flags:
        first, last = flags["array"].split("%")[0].split("-")  # 0-1%2: tasks 0, 1; 2 at once
        tasks = list(range(int(first), int(last) + 1))
    for task in tasks:
        job = f"{job_id}" if task is None else f"{job_id}_{task}"
        (_state_dir() / f"{job}.task").write_text(json.dumps([str(job_id), str(task), str(script)]))
        _set_state(job, "PENDING")
    print(f"Submitted batch job {job_id}")
    return 0


def _schedule(ids: list[str]) -> None:
    """Start the pending tasks of ``ids`` (once each): a job starts when the scheduler is
    first asked about it, never while ``sbatch`` is returning. submitit moves an array's
    pickles into the job's folders after ``sbatch`` answers; a job started at once raced
    with that (task 0 failed without a log under load)."""
    for path in sorted(_state_dir().glob("*.task")):
        if path.stem.split("_")[0] not in ids:
            continue
        try:  # O_EXCL: two concurrent sacct calls start a task once
            os.close(os.open(path.with_suffix(".started"), os.O_CREAT | os.O_EXCL))
        except FileExistsError:
            continue
        subprocess.Popen(
            [sys.executable, __file__, "_run", *json.loads(path.read_text())],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )


def _run(job_id: str, task: str, script: str) -> int:
    """One task of a submitted job (sbatch's background process)."""
    env = {
        **os.environ,
        "SLURM_JOB_ID": job_id,
        "SLURM_NTASKS": "1",
        "SLURM_JOB_NUM_NODES": "1",
        "SLURM_NODEID": "0",
        "SLURM_JOB_NODELIST": "localhost",
        "SLURM_PROCID": "0",
        "SLURM_LOCALID": "0",
    }
    job = job_id
    if task != "None":
        env |= {"SLURM_ARRAY_JOB_ID": job_id, "SLURM_ARRAY_TASK_ID": task}
        job = f"{job_id}_{task}"
    _set_state(job, "RUNNING")
    code = subprocess.call(["bash", script], env=env)
    if (_state_dir() / f"{job}.state").read_text() != "CANCELLED":
        _set_state(job, "COMPLETED" if code == 0 else "FAILED")
    return code


def srun(args: list[str]) -> int:
    """``srun [--unbuffered] [--output PATTERN] [--error PATTERN] COMMAND...``."""
    job = os.environ.get("SLURM_ARRAY_JOB_ID", os.environ["SLURM_JOB_ID"])
    fill = {
        "%A": job,
        "%a": os.environ.get("SLURM_ARRAY_TASK_ID", ""),
        "%j": os.environ["SLURM_JOB_ID"],
        "%t": "0",
    }
    streams: dict[str, str] = {}
    while args and args[0].startswith("--"):
        flag = args.pop(0)
        if flag in ("--output", "--error"):
            pattern = args.pop(0)
            for key, value in fill.items():
                pattern = pattern.replace(key, value)
            streams[flag] = pattern
    with (
        open(streams.get("--output", os.devnull), "a") as out,
        open(streams.get("--error", streams.get("--output", os.devnull)), "a") as err,
    ):
        return subprocess.call(args, stdout=out, stderr=err)


def _jobs(ids: list[str]) -> list[tuple[str, str]]:
    found = []
    for path in sorted(_state_dir().glob("*.state")):
        if path.stem.split("_")[0] in ids:
            found.append((path.stem, path.read_text()))
    return found


def _ids(args: list[str]) -> list[str]:
    return [args[i + 1] for i, arg in enumerate(args[:-1]) if arg == "-j"]


def sacct(args: list[str]) -> int:
    """``sacct -o JobID,State,NodeList --parsable2 -j ID [-j ID ...]``."""
    _schedule(_ids(args))
    print("JobID|State|NodeList")
    for job, state in _jobs(_ids(args)):
        print(f"{job}|{state}|localhost")
    return 0


def squeue(args: list[str]) -> int:
    """``squeue -j ID``: the jobs not finished yet."""
    ids = _ids(args) or [p.stem for p in _state_dir().glob("*.json")]
    _schedule(ids)
    print("JOBID STATE")
    for job, state in _jobs(ids):
        if state in ("PENDING", "RUNNING"):
            print(f"{job} {state}")
    return 0


def scancel(args: list[str]) -> int:
    """``scancel ID [--signal SIG]``: marks the job's tasks CANCELLED (they are not killed)."""
    ids = [arg.split("_")[0] for arg in args if arg[:1].isdigit()]
    for job, _ in _jobs(ids):
        _set_state(job, "CANCELLED")
    return 0


if __name__ == "__main__":
    command, *rest = sys.argv[1:]
    if command == "_run":
        sys.exit(_run(*rest))
    handlers = {"sbatch": sbatch, "srun": srun, "sacct": sacct, "squeue": squeue}
    sys.exit(handlers.get(command, scancel)(rest))
