"""REST routes of the CMP library: save the lab's CMP by name, list, read, load into the lab, delete.

The library is the named rows of the CMP database (:mod:`app.store.lab_database`; the JSON folder
of older labs is imported into it once, and ``GET /api/database/rows/{id}`` exports a row as such a
file). The file is read and written here, on the request's thread; the engine only exports a CMP
(a copy) or loads one that was already validated, so a slow disk never stalls learning.
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Path, Request, Response

from app.api.library_schemas import LibraryEntry, LibraryList, LibraryLoad, LibrarySave
from app.api.schema_types import ERROR_RESPONSES
from app.engine import commands as c
from app.engine import serialize
from app.engine.cmp_io import build_cmp
from app.engine.engine import Engine
from app.store.lab_database import LabDatabase
from app.store.library import NAME_PATTERN, NAME_RULE

router = APIRouter(prefix="/api/library", tags=["library"], responses=ERROR_RESPONSES)
Name = Path(..., pattern=NAME_PATTERN, max_length=64, description=f"library name: {NAME_RULE}")


def library(request: Request) -> LabDatabase:
    return request.app.state.database


def _engine(request: Request) -> Engine:
    return request.app.state.engine


def _entry(name: str, saved_at: float, size: int) -> LibraryEntry:
    return LibraryEntry(name=name, saved_at=saved_at, size_bytes=size)


def _row(request: Request, name: str):
    try:
        return library(request).library_get(name)
    except KeyError:
        raise HTTPException(404, f"no CMP named {name!r} in the library ({library(request).path})") from None


@router.get("")
def list_library(request: Request) -> LibraryList:
    """Every saved CMP: name, time saved [s since the epoch] and size of its JSON [B]; the database
    that holds them and the JSON folder of older labs that was imported into it."""
    return LibraryList(
        folder=str(request.app.state.library.folder),
        database=str(library(request).path),
        entries=[_entry(*e) for e in library(request).library()],
    )


@router.get("/{name}")
def read_entry(request: Request, name: str = Name) -> dict:
    """The saved CMP, in the format of ``GET /api/cmp`` (404 if there is none of that name)."""
    return _row(request, name).cmp


@router.put("/{name}")
def save_entry(request: Request, body: LibrarySave | None = None, name: str = Name) -> LibraryEntry:
    """Save the CMP of one target (default the active one) under ``name``; replaces an older one
    in the same transaction."""
    engine = _engine(request)
    cmp_json = engine.call(c.ExportCMP((body or LibrarySave()).target))
    snap = engine.snapshot()
    j = cmp_json["target"]
    target = snap.targets[j] if j < len(snap.targets) else tuple(cmp_json["dmp"]["g"])
    row = library(request).library_put(name, snap.task, cmp_json, target)
    return _entry(name, row.saved_at, len(serialize.dumps(row.cmp)))


@router.post("/{name}/load")
def load_entry(request: Request, body: LibraryLoad | None = None, name: str = Name) -> Response:
    """Load the saved CMP into a target (default the active one), validated like ``PUT /api/cmp``."""
    loaded = build_cmp(_row(request, name).cmp)
    target = (body or LibraryLoad()).target
    _engine(request).call(c.LoadCMP(target, loaded))
    return Response(_engine(request).bodies().state, media_type="application/json")


@router.delete("/{name}")
def delete_entry(request: Request, name: str = Name) -> dict:
    """Delete a saved CMP (404 if there is none of that name)."""
    _row(request, name)
    try:
        library(request).library_delete(name)
    except KeyError:
        raise HTTPException(404, f"no CMP named {name!r} in the library") from None
    return {"deleted": name}
