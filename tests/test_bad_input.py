"""Bad command-line input: one ``error: <key>: ...`` line on stderr, exit code 2, no results.

Covers the three places an error can surface: Hydra composing the config (wrong type, unknown
key or option, unparsable override), :func:`omniexp.config.validate` (values out of range,
cross-key checks, ``+`` keys no schema knows), and building the env (a ``_target_`` that
does not exist, the task distribution's cross-key checks). All three come before Hydra
creates the run folder (``omniexp.build.ValidateFirst``).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import TINY, run_cli

#: End-to-end: every test runs the command line in a subprocess.
pytestmark = pytest.mark.slow

BAD = [
    # composition: the schemas
    ("env.dt=abc", "env.dt: Value 'abc' of type 'str' could not be converted to Float"),
    ("trainer.total_steps=1.5", "trainer.total_steps: Value '1.5' of type 'float'"),
    ("env.foo=1", "env.foo: unknown key; allowed: dt, width,"),
    ("env=nope", "env: unknown option 'nope'; allowed: empty, paper"),
    ("env.dt=[", "cannot parse override 'env.dt=['"),
    # validate(): ranges and cross-key checks
    ("env.dt=-0.1", "env.dt: must be > 0 (seconds), got -0.1"),
    ("env.kinematics.wheel_radius=0", "env.kinematics.wheel_radius: must be > 0"),
    ("env.obstacles.count=-1", "env.obstacles.count: must be an integer >= 0, got -1"),
    ("env.start=[12,2,0]", "env.start: must be [x, y, theta_deg] with 0 < x < 10.0"),
    ("reward.k3=-1", "reward.k3: must be >= 0, got -1.0"),
    ("agent.gamma=1.5", "agent.gamma: must be in (0, 1], got 1.5"),
    ("action.power=0", "action.power: must be > 0 (wheel speed = limit"),
    ("agent.tau=0", "agent.tau: must be in (0, 1], got 0.0"),
    ("agent.batch_size=20000", "agent.batch_size: must be <= agent.buffer_size (10000)"),
    ("trainer.total_steps=0", "trainer.total_steps: must be an integer >= 1, got 0"),
    ("+agent.foo=1", "agent.foo: unknown key; allowed: _target_, actor_lr,"),
    # building the env: a class that does not exist, the task distribution's own checks
    ("state._target_=omniexp.env.states.Nope", "state: cannot build 'omniexp.env.states.Nope'"),
    (
        "env.task.tight_fraction=0.3 env.task.tight_margin=0.1",
        "env.task.tight_margin: must be > env.task.pose_margin (0.2 m), got 0.1",
    ),
    (
        "env.task.distance_curriculum_episodes=10 env.task.curriculum_start_distance=0.5",
        "env.task.curriculum_start_distance: must be > env.task.min_target_distance (1.0 m)",
    ),
    (
        "env.task.min_target_distance=50",
        "env.task.min_target_distance: must be in [0, 13.223) (the diagonal",
    ),
]


@pytest.mark.parametrize(("override", "expected"), BAD, ids=[b[0] for b in BAD])
def test_bad_override_gives_one_line_and_no_results(
    tmp_path: Path, override: str, expected: str
) -> None:
    run_dir = tmp_path / "run"
    proc = run_cli(*TINY, *override.split(), f"hydra.run.dir={run_dir}", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr[-2000:]
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, proc.stderr[-2000:]
    assert lines[0].startswith(f"error: {expected}")
    assert not run_dir.exists()  # found before Hydra creates the folder


def test_hydra_full_error_still_gives_the_traceback(tmp_path: Path) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "omniexp.run", "env.dt=abc", f"hydra.run.dir={tmp_path / 'run'}"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "HYDRA_FULL_ERROR": "1"},
    )
    assert proc.returncode == 1
    assert "Traceback (most recent call last)" in proc.stderr


def test_an_unexpected_error_says_what_and_where_in_one_line() -> None:
    from omniexp.run import unexpected_line

    def check() -> None:
        raise AssertionError  # what optuna's storage check raised: no message

    try:
        check()
    except AssertionError as exc:
        line = unexpected_line(exc)
    assert line.startswith("AssertionError: (no message) at test_bad_input.py:")
    assert " in check " in line and "HYDRA_FULL_ERROR=1" in line and "\n" not in line
