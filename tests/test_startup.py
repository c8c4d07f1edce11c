"""Start-up cost of a user error: ``python -m omniexp.run <bad override>`` reports it without
importing the training stack (torch, TensorBoard, matplotlib), so it costs about Hydra's own
start-up; ``omniexp.floor`` never imports it. Checked on the import log of the real command,
not on a timing."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

#: End-to-end: every test runs the command line in a subprocess.
pytestmark = pytest.mark.slow

#: Top-level packages a config error must not import.
HEAVY = {"torch", "matplotlib", "tensorboard"}

BAD = [
    ("env.dt=-1", "env.dt: must be > 0 (seconds), got -1.0"),  # validate(): a value
    ("network.activation=gelu", "network.activation: must be one of tanh,"),  # validate()
    ("+agent.foo=1", "agent.foo: unknown key; allowed:"),  # validate(): a '+' key
    ("env.dt=abc", "env.dt: Value 'abc' of type 'str' could not be converted"),  # schema type
    ("agent=nope", "agent: unknown option 'nope'; allowed: ddpg, sac, td3"),  # unknown option
    ("env.dt=[", "cannot parse override 'env.dt=['"),  # the override parser
]


def imported_and_stderr(
    *args: str, cwd: Path, module: str = "omniexp.run"
) -> tuple[int, set[str], list[str]]:
    """Run ``python -X importtime -m MODULE ARGS``: its exit code, the top-level packages it
    imported and its other stderr lines."""
    proc = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", module, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "HYDRA_FULL_ERROR": "0"},
    )
    imported: set[str] = set()
    other: list[str] = []
    for line in proc.stderr.splitlines():
        if line.startswith("import time:"):
            imported.add(line.rsplit("|", 1)[1].strip().split(".")[0])
        elif line.strip():
            other.append(line)
    return proc.returncode, imported, other


@pytest.mark.parametrize(("override", "expected"), BAD, ids=[b[0] for b in BAD])
def test_config_error_does_not_import_the_training_stack(
    tmp_path: Path, override: str, expected: str
) -> None:
    code, imported, stderr = imported_and_stderr(
        override, f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path
    )
    assert code == 2, stderr
    assert len(stderr) == 1 and stderr[0].startswith(f"error: {expected}"), stderr
    assert {"hydra", "omniexp"} <= imported  # the import log was read
    assert not imported & HEAVY, f"imported {sorted(imported & HEAVY)} before reporting the error"


def test_reference_controller_floor_never_imports_torch(tmp_path: Path) -> None:
    """``omniexp.floor`` drives the classical controller: no learner, so neither a bad value
    nor a whole run imports the training stack."""
    code, imported, stderr = imported_and_stderr(
        "env.dt=-1", f"hydra.run.dir={tmp_path / 'bad'}", cwd=tmp_path, module="omniexp.floor"
    )
    assert code == 2 and stderr == ["error: env.dt: must be > 0 (seconds), got -1.0"], stderr
    assert not imported & HEAVY, sorted(imported & HEAVY)
    code, imported, stderr = imported_and_stderr(
        f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path, module="omniexp.floor"
    )
    assert code == 0, stderr
    assert (tmp_path / "run" / "metrics.json").is_file()
    assert "omniexp" in imported and not imported & {"torch", "tensorboard"}
