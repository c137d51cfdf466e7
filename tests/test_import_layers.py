"""Imports point down the pipeline, never back up (ARCHITECTURE.md "The shape of the system").

Every module of the package is parsed with ``ast`` (imports inside functions included) and
each ``blobmocap`` import is checked against the layer rules below. Layers, bottom up:

    0  conventions, types, errors
    1  geometry, calib, colour, background, body, metrics   (maths and models)
    2  stages                                             (pure per-frame stages)
    3  io                                                 (files)
    4  runtime, studio                                    (concurrency / the synthetic studio)
    5  cli

A module may import its own layer (within its package) or lower layers; stages never import
io, runtime, studio or cli; the studio never imports stages or runtime (it must not know the
method it is used to test).
"""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "blobmocap"

LAYER = {
    "conventions": 0, "types": 0, "errors": 0,
    "geometry": 1, "calib": 1, "colour": 1, "background": 1, "body": 1, "metrics": 1,
    "stages": 2,
    "io": 3,
    "runtime": 4, "studio": 4, "viewer": 4,
    "benchmarks": 5, "demo": 5, "render": 5,
    "cli": 5,
}
FORBIDDEN = {
    "stages": {"io", "runtime", "studio", "cli"},
    "studio": {"stages", "runtime", "cli"},
    "geometry": {"calib", "colour", "background", "body", "stages"},
}


def top(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] != "blobmocap" or len(parts) < 2:
        return None
    return parts[1]


def imports_of(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.extend(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append(node.module)
    return out


def test_every_module_is_in_a_layer() -> None:
    for path in SRC.rglob("*.py"):
        rel = path.relative_to(SRC)
        name = rel.parts[0].removesuffix(".py")
        if name == "__init__":
            continue
        assert name in LAYER, f"{rel}: add it to the layer table"


def test_imports_point_down() -> None:
    wrong = []
    for path in SRC.rglob("*.py"):
        rel = path.relative_to(SRC)
        me = rel.parts[0].removesuffix(".py")
        if me == "__init__":
            continue
        for mod in imports_of(path):
            other = top(mod)
            if other is None or other == me:
                continue
            if other in FORBIDDEN.get(me, set()) or LAYER[other] > LAYER[me]:
                wrong.append(f"{rel} imports {mod}")
    assert not wrong, "imports that point up the pipeline:\n" + "\n".join(wrong)
