"""The one architectural rule: cmp/ is pure (numpy + Pinocchio), it never pulls in I/O, servers or app/."""

import ast
import json
import pathlib
import subprocess
import sys

import cmp

CMP_DIR = pathlib.Path(cmp.__file__).parent
BANNED_IMPORTS = {
    "fastapi",
    "viser",
    "pydantic",
    "uvicorn",
    "starlette",
    "httpx",
    "threading",
    "socket",
    "socketserver",
    "asyncio",
    "http",
    "multiprocessing",
    "concurrent",
    "matplotlib",
    "tqdm",
    "app",
}
BANNED_AT_RUNTIME = [
    "fastapi",
    "viser",
    "pydantic",
    "uvicorn",
    "starlette",
    "httpx",
    "socketserver",
    "http.server",
    "asyncio",
    "matplotlib",
    "tqdm",
    "app",
]

_PROBE = """
import importlib, json, pkgutil, sys
import cmp
names = sorted(m.name for m in pkgutil.walk_packages(cmp.__path__, "cmp."))
for name in names:
    importlib.import_module(name)
print(json.dumps({"submodules": names, "loaded": sorted(sys.modules)}))
"""


def _imported_roots(path):
    roots = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
        elif (
            isinstance(node, ast.Call)
            and getattr(node.func, "attr", getattr(node.func, "id", "")) in ("import_module", "__import__")
            and node.args
            and isinstance(node.args[0], ast.Constant)
        ):
            roots.add(str(node.args[0].value).split(".")[0])
    return roots


def test_importing_every_cmp_module_loads_no_server_or_ui_library():
    """In a fresh interpreter, importing cmp and all its submodules leaves FastAPI, viser, pydantic, uvicorn,
    servers, plotting and app/ out of sys.modules."""
    out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True, check=True, timeout=120)
    report = json.loads(out.stdout)
    expected = {f"cmp.{p.stem}" for p in CMP_DIR.glob("*.py") if p.stem != "__init__"}
    assert expected <= set(report["submodules"])
    loaded = set(report["loaded"])
    offenders = sorted(m for m in loaded for banned in BANNED_AT_RUNTIME if m == banned or m.startswith(banned + "."))
    assert offenders == []


def test_no_cmp_source_file_imports_io_libraries():
    """No file in cmp/ imports fastapi, viser, pydantic, uvicorn, starlette, threading, socket, matplotlib or app."""
    files = sorted(CMP_DIR.rglob("*.py"))
    assert len(files) >= 12
    offenders = {str(p.relative_to(CMP_DIR)): sorted(_imported_roots(p) & BANNED_IMPORTS) for p in files}
    assert {k: v for k, v in offenders.items() if v} == {}


def test_cmp_third_party_imports_are_numpy_and_pinocchio_only():
    """Apart from the standard library and cmp itself, cmp/ imports only numpy and pinocchio."""
    third_party = set()
    for p in CMP_DIR.rglob("*.py"):
        third_party |= {r for r in _imported_roots(p) if r not in sys.stdlib_module_names}
    assert third_party <= {"numpy", "pinocchio", "cmp"}


def test_import_scanner_detects_banned_imports(tmp_path):
    """The static scanner sees plain, dotted, from- and importlib imports (so the checks above can fail)."""
    src = tmp_path / "bad.py"
    src.write_text(
        "import threading\nimport http.server as hs\nfrom fastapi import FastAPI\nfrom . import sibling\n"
        "import importlib\nviser = importlib.import_module('viser')\n"
    )
    assert _imported_roots(src) & BANNED_IMPORTS == {"threading", "http", "fastapi", "viser"}
