"""Where the configs and the code version come from, in a checkout and in an installed wheel.

A checkout (a clone on ``PYTHONPATH`` or an editable install) keeps the configs in the
top-level ``conf/`` beside the package, and its commit in git. A wheel carries a copy of
``conf/`` as ``omniexp/conf/`` and the commit it was built from as ``omniexp/_build_info.json``;
both are written by the build (``build_hooks.py`` at the top of the checkout).
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
#: The configs of a checkout: the top-level conf/ that users edit.
CHECKOUT_CONF = PACKAGE_DIR.parent / "conf"
#: The copy of conf/ a wheel carries.
PACKAGED_CONF = PACKAGE_DIR / "conf"
#: The commit a wheel was built from (absent in a checkout).
BUILD_INFO = PACKAGE_DIR / "_build_info.json"


def config_dir() -> str:
    """Hydra's primary config directory: the wheel's ``omniexp/conf`` when installed from a
    wheel, else the checkout's top-level ``conf/``."""
    if (PACKAGED_CONF / "config.yaml").is_file():
        return str(PACKAGED_CONF)
    return str(CHECKOUT_CONF)


def build_info() -> dict[str, str]:
    """What the build recorded (``commit``, ``describe``); empty in a checkout."""
    try:
        info = json.loads(BUILD_INFO.read_text())
    except (OSError, ValueError):
        return {}
    return {str(k): str(v) for k, v in info.items() if v} if isinstance(info, dict) else {}


def git_describe(root: Path) -> str | None:
    """``git describe --always --dirty=+dirty`` of the work tree at ``root``, or ``None``."""
    try:
        rev = subprocess.run(
            ["git", "-C", str(root), "describe", "--always", "--dirty=+dirty", "--abbrev=12"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return rev or None


def code_version() -> str:
    """``<version>+git.<describe>``: the commit of the checkout this package runs from
    (``+dirty`` if modified) or the one an installed wheel was built from; else the package
    version."""
    from omniexp import __version__

    describe = build_info().get("describe")
    root = PACKAGE_DIR.parent
    if describe is None and (root / "pyproject.toml").is_file():  # a checkout, not site-packages
        describe = git_describe(root)
    return f"{__version__}+git.{describe}" if describe else __version__
