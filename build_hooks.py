"""Build steps (``[tool.setuptools.cmdclass]`` in pyproject.toml): put the configs and the
commit into the wheel.

- ``build_py`` copies the top-level ``conf/**/*.yaml`` into the wheel as ``omniexp/conf/``
  (the checkout keeps ``conf/`` where users edit it) and writes ``omniexp/_build_info.json``
  with the commit (``git describe``), which ``omniexp.paths.code_version`` reads in an installed
  copy. An editable install needs neither: it reads ``conf/`` and git from the checkout.
- ``sdist`` writes ``_build_info.json`` into the source archive, so a wheel built from it
  (``python -m build`` builds the wheel from the sdist, away from git) keeps the commit.

Why not setuptools-scm: it derives the package *version* from git (``0.1.dev<N>+g<hash>``
here, the repository has no tags) and is a build dependency more; this project keeps its
version and only needs the commit, which one ``git describe`` at build time records.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

from setuptools.command.build_py import build_py
from setuptools.command.sdist import sdist

ROOT = Path(__file__).resolve().parent
INFO_NAME = "_build_info.json"


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", "-C", str(ROOT), *args], capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return out or None


def build_info() -> dict[str, str] | None:
    """The commit of the checkout being built; else what an sdist recorded; else ``None``."""
    describe = _git("describe", "--always", "--dirty=+dirty", "--abbrev=12")
    commit = _git("rev-parse", "HEAD")
    if describe and commit:
        return {"commit": commit, "describe": describe}
    recorded = ROOT / "omniexp" / INFO_NAME  # only in an unpacked sdist
    if recorded.is_file():
        return json.loads(recorded.read_text())
    return None


def _write_info(package_dir: Path) -> list[str]:
    info = build_info()
    if info is None:
        return []
    path = package_dir / INFO_NAME
    path.unlink(missing_ok=True)  # may be a hard link into the source tree (sdist)
    path.write_text(json.dumps(info, indent=2, sort_keys=True) + "\n")
    return [str(path)]


class BuildPy(build_py):
    """build_py, plus ``omniexp/conf/`` and ``omniexp/_build_info.json`` in the build."""

    def run(self) -> None:
        super().run()
        self._extra: list[str] = []
        if self.editable_mode:
            return
        package_dir = Path(self.build_lib) / "omniexp"
        target = package_dir / "conf"
        shutil.rmtree(target, ignore_errors=True)  # no stale presets from an earlier build
        for source in sorted((ROOT / "conf").rglob("*.yaml")):
            dest = target / source.relative_to(ROOT / "conf")
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source, dest)
            self._extra.append(str(dest))
        if not self._extra:
            raise RuntimeError(f"no configs found in {ROOT / 'conf'}")
        self._extra += _write_info(package_dir)

    def get_outputs(self, include_bytecode: bool = True) -> list[str]:
        return [*super().get_outputs(include_bytecode), *getattr(self, "_extra", [])]


class Sdist(sdist):
    """sdist, plus ``omniexp/_build_info.json`` in the archive."""

    def make_release_tree(self, base_dir: str, files: list[str]) -> None:
        super().make_release_tree(base_dir, files)
        _write_info(Path(base_dir) / "omniexp")
