"""Layers import one way: sim <- env <- controllers <- agents <- train <- population <- CLIs.

Each module may import modules of its own layer or below, never above. Imports under
``if TYPE_CHECKING:`` (annotations only) are not counted.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = ROOT / "omniexp"

#: Layer of a module, by its dotted name's prefix (longest match wins); bottom first.
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    (
        "base",
        (
            "omniexp",
            "omniexp.errors",
            "omniexp.atomic",
            "omniexp.schema",
            "omniexp.config",
            "omniexp.runfiles",
            "omniexp.paths",
            "omniexp.stop",
            "omniexp.rundir",
            "omniexp.sim",
        ),
    ),
    ("env", ("omniexp.env",)),
    ("controllers", ("omniexp.controllers",)),
    ("agents", ("omniexp.agents",)),
    ("train", ("omniexp.train", "omniexp.build")),
    ("population", ("omniexp.population",)),
    (
        "cli",
        (
            "omniexp.run",
            "omniexp.floor",
            "omniexp.evaluate",
            "omniexp.ensemble",
            "omniexp.robustness",
            "omniexp.inspect_run",
            "omniexp.report",
            "omniexp.index",
            "omniexp.summary",
            "omniexp.hints",
            "omniexp.export",
        ),
    ),
)
RANK = {prefix: rank for rank, (_, prefixes) in enumerate(LAYERS) for prefix in prefixes}


def layer_of(module: str) -> int:
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        prefix = ".".join(parts[:n])
        if prefix in RANK:
            return RANK[prefix]
    raise AssertionError(f"{module}: in no layer; add it to LAYERS")


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def runtime_imports(tree: ast.Module, module: str) -> list[tuple[int, str]]:
    """(line, imported omniexp module) of every import outside ``if TYPE_CHECKING:``."""
    skipped: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skipped.update(id(n) for stmt in node.body for n in ast.walk(stmt))
    package = module.rsplit(".", 1)[0] if not module.endswith("__init__") else module
    found = []
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.startswith("omniexp")]
        elif isinstance(node, ast.ImportFrom):
            name = node.module or ""
            if node.level:  # relative import
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                name = ".".join([*base, name]) if name else ".".join(base)
            if name.startswith("omniexp"):
                found.append((node.lineno, name))
    return found


def test_every_import_points_down() -> None:
    upward = []
    for path in sorted(PACKAGE.rglob("*.py")):
        module = module_name(path)
        rank = layer_of(module)
        for line, imported in runtime_imports(ast.parse(path.read_text()), module):
            if layer_of(imported) > rank:
                upward.append(
                    f"{path.relative_to(ROOT)}:{line}: {module} ({LAYERS[rank][0]}) imports "
                    f"{imported} ({LAYERS[layer_of(imported)][0]})"
                )
    assert not upward, "imports that point up:\n" + "\n".join(upward)


def test_the_check_sees_an_upward_import() -> None:
    tree = ast.parse("from omniexp.train.trainer import Trainer\nimport omniexp.run\n")
    imported = [name for _, name in runtime_imports(tree, "omniexp.env.omni_pose_env")]
    assert imported == ["omniexp.train.trainer", "omniexp.run"]
    assert all(layer_of(name) > layer_of("omniexp.env.omni_pose_env") for name in imported)
    guarded = ast.parse(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import omniexp.run\n"
    )
    assert runtime_imports(guarded, "omniexp.sim.world") == []
