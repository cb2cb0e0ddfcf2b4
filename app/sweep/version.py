"""What a sweep's row was computed with: a fingerprint of the code and libraries its numbers come
from (:func:`code_version`), recorded in every row (``code``).

A sweep resumed after an upgrade would otherwise keep the rows of the old code beside the new
ones, as if one experiment. A row of another fingerprint is therefore not done: the sweep runs it
again and says how many (``cmp-lab sweep``'s first line). The fingerprint covers the sources of
the library (``cmp``) and of the experiment and its metrics (``app.reproduce``), and the versions
of what computes or ships numbers: numpy (its BLAS kernels round products their own way),
Pinocchio (the dynamics) and example-robot-data (the URDFs). Each worker records its own, so a
Ray node with other code shows as such.
"""

from __future__ import annotations

import functools
import hashlib
from importlib import metadata
from pathlib import Path

DISTRIBUTIONS = ("numpy", "pin", "example-robot-data")
"""The installed distributions whose versions the fingerprint holds (a missing one counts as such)."""


@functools.cache
def code_version() -> str:
    """12 hex digits: a hash of the sources of ``cmp`` and ``app.reproduce`` and the versions of
    :data:`DISTRIBUTIONS`. The same in every process of one installation."""
    import app.reproduce
    import cmp

    h = hashlib.sha256()
    for package in (cmp, app.reproduce):
        root = Path(str(package.__file__)).parent
        for path in sorted(root.rglob("*.py")):
            h.update(f"{package.__name__}/{path.relative_to(root).as_posix()}\0".encode())
            h.update(path.read_bytes())
    for name in DISTRIBUTIONS:
        try:
            version = metadata.version(name)
        except metadata.PackageNotFoundError:
            version = "missing"
        h.update(f"{name}=={version}\0".encode())
    return h.hexdigest()[:12]
