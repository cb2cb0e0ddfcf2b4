"""The wings of app/ import only downward, and no module imports itself round a cycle.

    cmp  <-  app.settings, app.origins  <-  app.engine  <-  app.store  <-  app.api, app.viewer, app.sweep  <-  app (top)

- ``app.settings`` is what every wing reads (ports, pacing, the write token); it imports no app module.
  ``app.origins`` beside it is the lab's own hosts and origins, which the API and the viewer check.
- ``app.engine`` owns the learning state and does no I/O of its own: no files, no HTTP, no viser.
- ``app.store`` keeps what the engine holds on disk: it reads snapshots and sends engine commands.
- ``app.api`` and ``app.viewer`` are the two faces of the lab, side by side: neither imports the other.
  ``app.sweep`` beside them runs the reproduction (``app.reproduce``) many times and writes with ``app.store``.
- The top (``app.main``, ``app.cli``, ``app.server``, the reproduction) composes them.

Imports are read with :mod:`ast` from the source, lazy ones inside functions included.
"""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = {
    "app.settings": 1,
    "app.origins": 1,
    "app.reproduce": 2,
    "app.engine": 2,
    "app.store": 3,
    "app.api": 4,
    "app.viewer": 4,
    "app.sweep": 4,
}
TOP = 5  # modules directly in app/ other than settings


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@functools.cache
def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted((ROOT / "app").rglob("*.py"))}


def imported(path: Path, known: set[str]) -> set[str]:
    """The app modules that ``path`` imports (``from app.x import y`` counts ``app.x.y`` if a module)."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{a.name}" for a in node.names)
    return {m for m in found if m in known and m != "app"}


def layer(module: str) -> int:
    for prefix, rank in LAYERS.items():
        if module == prefix or module.startswith(prefix + "."):
            return rank
    if module.startswith("cmp"):
        return 0
    return TOP


def wing(module: str) -> str:
    return ".".join(module.split(".")[:2])


@functools.cache
def graph() -> dict[str, set[str]]:
    mods = modules()
    return {m: imported(p, set(mods)) for m, p in mods.items()}


def test_every_app_module_has_a_place_in_the_picture():
    """Every package under app/ is one of the layers above (a new wing must be placed in it)."""
    packages = {module_name(p.parent) for p in (ROOT / "app").rglob("*.py") if p.parent != ROOT / "app"}
    assert packages <= set(LAYERS), sorted(packages - set(LAYERS))


def not_below(module: str, imports: set[str]) -> list[str]:
    """The imports of ``module`` from another wing that is not below it (the top may import itself)."""
    return sorted(
        m for m in imports if wing(m) != wing(module) and (layer(m) > layer(module) or layer(m) == layer(module) != TOP)
    )


@pytest.mark.parametrize("module", sorted(modules()))
def test_imports_point_down(module):
    """A module imports only its own wing or a wing below it; api and viewer not each other."""
    assert not not_below(module, graph()[module]), f"{module} imports a wing that is not below it"


def test_no_import_cycles():
    """No module reaches itself through the modules it imports (Tarjan's strongly connected components)."""
    g = graph()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in g[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in g[v]:
                cycles.append(sorted(component))

    for v in sorted(g):
        if v not in index:
            visit(v)
    assert not cycles, cycles


def test_the_layer_check_sees_an_upward_import(tmp_path):
    """The check itself: a lazy import of a wing above (or beside) the importer is found."""
    f = tmp_path / "x.py"
    f.write_text("def f():\n    from app.api.routes import router\n")
    imports = imported(f, {"app.api.routes", "app.api"})
    assert imports == {"app.api.routes"}
    assert not_below("app.engine.lab", imports) == ["app.api.routes"]
    assert not_below("app.viewer.gui", imports) == ["app.api.routes"]
    assert not_below("app.api.schemas", imports) == []
    assert not_below("app.main", imports) == []
