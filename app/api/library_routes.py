"""REST routes of the CMP library: save the lab's CMP by name, list, read, load into the lab, delete.

Files are read and written here, on the request's thread; the engine only exports a CMP (a copy)
or loads one that was already validated, so a slow disk never stalls learning.
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Path, Request, Response

from app.api.library_schemas import LibraryEntry, LibraryList, LibraryLoad, LibrarySave
from app.api.schema_types import ERROR_RESPONSES
from app.engine import commands as c
from app.engine.cmp_io import build_cmp
from app.engine.engine import Engine
from app.store.library import NAME_PATTERN, NAME_RULE, Library, NotInLibrary

router = APIRouter(prefix="/api/library", tags=["library"], responses=ERROR_RESPONSES)
Name = Path(..., pattern=NAME_PATTERN, max_length=64, description=f"library name: {NAME_RULE}")


def library(request: Request) -> Library:
    return request.app.state.library


def _engine(request: Request) -> Engine:
    return request.app.state.engine


def _entry(e) -> LibraryEntry:
    return LibraryEntry(name=e.name, saved_at=e.saved_at, size_bytes=e.size_bytes)


@router.get("")
def list_library(request: Request) -> LibraryList:
    """Every saved CMP: name, time saved [s since the epoch] and size [B]; and the folder."""
    lib = library(request)
    return LibraryList(folder=str(lib.folder), entries=[_entry(e) for e in lib.list()])


@router.get("/{name}")
def read_entry(request: Request, name: str = Name) -> dict:
    """The saved CMP, in the format of ``GET /api/cmp`` (404 if there is none of that name)."""
    try:
        return library(request).load(name)
    except NotInLibrary as exc:
        raise HTTPException(404, str(exc)) from None


@router.put("/{name}")
def save_entry(request: Request, body: LibrarySave | None = None, name: str = Name) -> LibraryEntry:
    """Save the CMP of one target (default the active one) under ``name``; replaces an older one atomically."""
    cmp_json = _engine(request).call(c.ExportCMP((body or LibrarySave()).target))
    return _entry(library(request).save(name, cmp_json))


@router.post("/{name}/load")
def load_entry(request: Request, body: LibraryLoad | None = None, name: str = Name) -> Response:
    """Load the saved CMP into a target (default the active one), validated like ``PUT /api/cmp``."""
    try:
        data = library(request).load(name)
    except NotInLibrary as exc:
        raise HTTPException(404, str(exc)) from None
    loaded = build_cmp(data)
    target = (body or LibraryLoad()).target
    _engine(request).call(c.LoadCMP(target, loaded))
    return Response(_engine(request).bodies().state, media_type="application/json")


@router.delete("/{name}")
def delete_entry(request: Request, name: str = Name) -> dict:
    """Delete a saved CMP (404 if there is none of that name)."""
    try:
        library(request).delete(name)
    except NotInLibrary as exc:
        raise HTTPException(404, str(exc)) from None
    return {"deleted": name}
