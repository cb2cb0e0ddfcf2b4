"""The CMP library: learned CMPs saved on disk by name, one JSON file each, written atomically.

A name is 1-64 characters of letters, digits, ``_``, ``-`` and ``.`` that starts with a letter or
digit, so it cannot leave the folder (no ``/``, no ``..``, no hidden files). The folder defaults
to ``$XDG_DATA_HOME/cmp-lab/library`` (``~/.local/share/cmp-lab/library``) and is set with
``--library DIR``. Files hold what ``GET /api/cmp`` returns plus the format version and a time
stamp; loading checks the version and hands the rest to :func:`app.engine.cmp_io.build_cmp`.
"""

from __future__ import annotations

import json
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.store.atomic import atomic_delete, atomic_write
from cmp.errors import CMPError

NAME_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$"
NAME_RULE = "1-64 letters, digits, '_', '-' or '.', starting with a letter or digit"
_NAME = re.compile(NAME_PATTERN)
FORMAT = "cmp-lab/cmp"  # the "format" field of a saved file
FORMAT_VERSION = 1  # bumped when the saved layout changes
MAX_FILE_BYTES = 8 * 1024 * 1024  # [B], a larger file is not a CMP this lab wrote
SUFFIX = ".json"


class LibraryError(CMPError, ValueError):
    """A library name or file is invalid (a 422 through REST)."""


class NotInLibrary(LibraryError, KeyError):
    """No CMP of that name is saved (a 404 through REST)."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


def default_folder() -> Path:
    """``$XDG_DATA_HOME/cmp-lab/library``, or ``~/.local/share/cmp-lab/library``."""
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "cmp-lab" / "library"


def check_name(name: str) -> str:
    """The name unchanged if it is a valid library name; LibraryError saying the rule otherwise."""
    if not isinstance(name, str) or not _NAME.match(name) or ".." in name:
        raise LibraryError(f"invalid library name {name!r}: use {NAME_RULE}")
    return name


@dataclass(frozen=True)
class Entry:
    name: str
    saved_at: float  # [s] since the epoch
    size_bytes: int


class Library:
    """One folder of saved CMPs. Stateless apart from the path: safe to use from any thread."""

    def __init__(self, folder: Path | str | None = None):
        self.folder = Path(folder) if folder is not None else default_folder()

    def path(self, name: str) -> Path:
        return self.folder / (check_name(name) + SUFFIX)

    def list(self) -> list[Entry]:
        if not self.folder.is_dir():
            return []
        out = []
        for p in sorted(self.folder.glob("*" + SUFFIX)):
            name = p.name[: -len(SUFFIX)]
            if _NAME.match(name) and p.is_file():
                st = p.stat()
                out.append(Entry(name, st.st_mtime, st.st_size))
        return out

    def save(self, name: str, cmp_json: dict[str, Any], before_replace=None) -> Entry:
        """Write one CMP (as exported by the lab) under ``name``, replacing any previous version."""
        path = self.path(name)
        saved_at = time.time()
        body = {"format": FORMAT, "format_version": FORMAT_VERSION, "saved_at": saved_at, "cmp": cmp_json}
        data = json.dumps(body, allow_nan=False).encode()
        if len(data) > MAX_FILE_BYTES:
            raise LibraryError(f"the CMP is {len(data)} bytes; the library keeps CMPs up to {MAX_FILE_BYTES} bytes")
        atomic_write(path, data, before_replace)
        return Entry(name, saved_at, len(data))

    def load(self, name: str) -> dict[str, Any]:
        """The saved CMP JSON of ``name`` (without the envelope); NotInLibrary or LibraryError."""
        path = self.path(name)
        try:
            size = path.stat().st_size
        except FileNotFoundError:
            raise NotInLibrary(f"no CMP named {name!r} in the library ({self.folder})") from None
        if size > MAX_FILE_BYTES:
            raise LibraryError(f"{path.name} is {size} bytes, more than the {MAX_FILE_BYTES} a saved CMP may have")
        try:
            body = json.loads(path.read_bytes())
        except (ValueError, UnicodeDecodeError) as exc:
            raise LibraryError(f"{path.name} is not valid JSON: {exc}") from None
        return unwrap(body, path.name)

    def delete(self, name: str) -> None:
        try:
            atomic_delete(self.path(name))
        except FileNotFoundError:
            raise NotInLibrary(f"no CMP named {name!r} in the library ({self.folder})") from None


def unwrap(body: Any, where: str) -> dict[str, Any]:
    """The CMP inside a saved file, after checking its format and version."""
    if not isinstance(body, dict) or body.get("format") != FORMAT or not isinstance(body.get("cmp"), dict):
        raise LibraryError(f"{where} is not a saved CMP (expected format {FORMAT!r})")
    if body.get("format_version") != FORMAT_VERSION:
        raise LibraryError(
            f"{where} has format version {body.get('format_version')!r}; this lab reads version {FORMAT_VERSION}"
        )
    return body["cmp"]
