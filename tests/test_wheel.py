"""The installed package: an sdist, a wheel built from it (away from git, as ``python -m
build`` does), installed into a fresh virtualenv, runs ``omniexp-run`` and ``omniexp-report``
from a temporary folder with the configs and the commit it was built from."""

from __future__ import annotations

import json
import os
import site
import subprocess
import sys
import zipfile
from pathlib import Path

from conftest import ROOT, TINY


def run(*args: str | Path, cwd: Path, timeout: float = 180) -> subprocess.CompletedProcess[str]:
    """Run a command without this checkout on PYTHONPATH (the venv must use its own copy)."""
    env = {k: v for k, v in os.environ.items() if k not in {"PYTHONPATH", "VIRTUAL_ENV"}}
    return subprocess.run(
        [str(a) for a in args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**env, "HYDRA_FULL_ERROR": "0"},
    )


def ok(proc: subprocess.CompletedProcess[str]) -> str:
    assert proc.returncode == 0, (proc.stdout[-2000:], proc.stderr[-2000:])
    return proc.stdout


def build_wheel(out: Path) -> Path:
    """sdist, then a wheel from the unpacked sdist (no git there: the sdist's record counts)."""
    hooks = "import sys, setuptools.build_meta as b; print(b.build_sdist(sys.argv[1]))"
    sdist = out / ok(run(sys.executable, "-c", hooks, out, cwd=ROOT)).splitlines()[-1]
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check"]
    ok(run(*pip, "wheel", "-q", "--no-build-isolation", "--no-deps", "-w", out, sdist, cwd=out))
    (wheel,) = out.glob("omniexp-*.whl")
    return wheel


def make_venv(path: Path) -> Path:
    """A fresh venv that sees this environment's packages (torch, hydra, ...) through a .pth
    file, as ``--system-site-packages`` would; this also works when the tests run in a
    virtualenv (nox). The .pth files of those folders (this checkout's editable install) are
    not processed. Returns its python."""
    ok(run(sys.executable, "-m", "venv", "--without-pip", path, cwd=path.parent))
    python = path / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    where = "import sysconfig; print(sysconfig.get_path('purelib'))"
    purelib = ok(run(python, "-c", where, cwd=path))
    parents = [p for p in (*site.getsitepackages(), site.getusersitepackages()) if Path(p).is_dir()]
    (Path(purelib.strip()) / "_parent_env.pth").write_text("\n".join(parents) + "\n")
    return python


def test_wheel_runs_from_any_folder(tmp_path: Path) -> None:
    dist = tmp_path / "dist"
    dist.mkdir()
    wheel = build_wheel(dist)
    names = set(zipfile.ZipFile(wheel).namelist())
    conf = {str(p.relative_to(ROOT)) for p in (ROOT / "conf").rglob("*.yaml")}
    assert {f"omniexp/{c}" for c in conf} <= names  # every preset, as omniexp/conf/...
    assert "hydra_plugins/omniexp_population_launcher/config.py" in names
    info = json.loads(zipfile.ZipFile(wheel).read("omniexp/_build_info.json"))
    head = ok(run("git", "-C", ROOT, "rev-parse", "HEAD", cwd=tmp_path)).strip()
    assert info["commit"] == head

    python = make_venv(tmp_path / "venv")
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "--python", python]
    ok(run(*pip, "install", "-q", "--no-deps", wheel, cwd=tmp_path))
    bin_dir = python.parent
    work = tmp_path / "work"
    work.mkdir()
    where = ok(run(python, "-c", "import omniexp.paths as p; print(p.config_dir())", cwd=work))
    assert Path(where.strip()).is_relative_to(tmp_path / "venv")  # the wheel's copy, not ROOT

    ok(run(bin_dir / "omniexp-run", *TINY, "hydra.run.dir=run", cwd=work))
    metrics = json.loads((work / "run" / "metrics.json").read_text())
    assert metrics["env_steps"] == 300
    assert f"+git.{head[:12]}" in metrics["code_version"]
    ok(run(bin_dir / "omniexp-report", "run", cwd=work))
    assert (work / "run" / "report" / "summary.md").is_file()
    ok(run(bin_dir / "omniexp-evaluate", "run", "--episodes", "2", cwd=work))
    assert json.loads((work / "run" / "evaluation.json").read_text())["summary"]["episodes"] == 2
    ok(run(bin_dir / "omniexp-index", "run", "--db", "run/index.sqlite", cwd=work))
    assert (work / "run" / "index.sqlite").is_file()
    assert sorted(p.name for p in work.iterdir()) == ["run"]  # nothing else written to the cwd
