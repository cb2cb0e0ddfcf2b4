"""The one exception hierarchy of the library: every error :mod:`cmp` raises derives from it."""

from __future__ import annotations


class CMPError(Exception):
    """Base class of every error raised by :mod:`cmp`."""


class ParameterError(CMPError, ValueError):
    """A parameter is out of its allowed range or has the wrong shape."""


class DivergenceError(CMPError, RuntimeError):
    """A simulation or learning update produced non-finite or exploding values."""
