"""Atomic file writes: a reader (or the next start) sees the old file or the new one, never half of one.

    write to a temporary file in the same folder -> flush + fsync -> os.replace -> fsync the folder

The temporary file lives beside the target so that ``os.replace`` is a rename within one file
system (atomic on POSIX). A crash before the rename leaves the previous version untouched and at
most a stray ``.*.tmp`` file, which :func:`stray_temporaries` finds and the library ignores.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

TMP_SUFFIX = ".tmp"


def fsync_dir(folder: Path) -> None:
    """Make a rename inside ``folder`` durable (no-op where directories cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write(path: Path, data: bytes, before_replace: Callable[[Path], None] | None = None) -> None:
    """Write ``data`` to ``path`` atomically; ``before_replace(tmp)`` is a hook for crash tests."""
    path = Path(path)
    folder = path.parent
    folder.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=TMP_SUFFIX, dir=folder)
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        if before_replace is not None:
            before_replace(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    fsync_dir(folder)


def atomic_delete(path: Path) -> None:
    """Remove ``path`` and make the removal durable."""
    Path(path).unlink()
    fsync_dir(Path(path).parent)


def stray_temporaries(folder: Path) -> list[Path]:
    """Temporary files left by writers that died before their rename."""
    return sorted(p for p in Path(folder).glob(f".*{TMP_SUFFIX}") if p.is_file())
