"""Bounded parameter fields: the one place where a parameter's default, range and unit live.

A parameter dataclass declares each number with :func:`bounded`; its ``__post_init__`` calls
:func:`check_bounds`. Everything else (the REST schemas, the viewer's sliders, the command
line) reads the range back with :func:`bounds_of` instead of writing it again::

    @dataclass(frozen=True)
    class Gains:
        kp: float = bounded(100.0, 0.0, 1e7, "N/m", "task stiffness, Eq. (8)", slider=(0.0, 1000.0))

        def __post_init__(self):
            check_bounds(self)

    bounds_of(Gains, "kp").hi  # 1e7
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from cmp.errors import ParameterError

_KEY = "cmp_bounds"


@dataclass(frozen=True)
class Bounds:
    """The allowed range of one parameter and how to show it.

    Attributes:
        lo, hi: limits [unit]; ``lo_open`` excludes lo itself (a strictly positive quantity).
        unit: SI unit, "" for dimensionless. doc: one line for schemas and tooltips.
        integer: the value is a whole number. slider: (lo, hi) of a GUI slider, a typical
            working range inside [lo, hi]; None: the whole range.
    """

    lo: float
    hi: float
    unit: str = ""
    doc: str = ""
    lo_open: bool = False
    integer: bool = False
    slider: tuple[float, float] | None = None

    def contains(self, value: Any) -> bool:
        """Whether ``value`` is an allowed value (finite, of the right kind, in range)."""
        if isinstance(value, bool):
            return False
        if self.integer and not isinstance(value, int | np.integer):
            return False
        if not isinstance(value, int | float | np.integer | np.floating) or not np.isfinite(value):
            return False
        return bool((self.lo < value if self.lo_open else self.lo <= value) and value <= self.hi)

    def describe(self) -> str:
        """The range as text: ``(0, 1e+07] N/m``."""
        left = "(" if self.lo_open else "["
        unit = f" {self.unit}" if self.unit else ""
        return f"{left}{_num(self.lo)}, {_num(self.hi)}]{unit}"

    @property
    def slider_range(self) -> tuple[float, float]:
        """(lo, hi) for a GUI slider."""
        return self.slider if self.slider is not None else (self.lo, self.hi)


def _num(x: float) -> str:
    """A number as people write it: 100, 0.5, 1e7, 1e-3."""
    return f"{x:g}".replace("e+0", "e").replace("e+", "e").replace("e-0", "e-")


def bounded(
    default: float,
    lo: float,
    hi: float,
    unit: str = "",
    doc: str = "",
    *,
    lo_open: bool = False,
    integer: bool = False,
    slider: tuple[float, float] | None = None,
) -> Any:
    """A dataclass field with a default and a range (checked by :func:`check_bounds`)."""
    b = Bounds(float(lo), float(hi), unit, doc, lo_open, integer, slider)
    if not b.contains(default):
        raise ParameterError(f"default {default!r} is outside its own range {b.describe()}")
    return dataclasses.field(default=default, metadata={_KEY: b})


def bounds_of(cls_or_obj: Any, name: str) -> Bounds:
    """The :class:`Bounds` of field ``name`` of a parameter dataclass (class or instance)."""
    for f in dataclasses.fields(cls_or_obj):
        if f.name == name and _KEY in f.metadata:
            return f.metadata[_KEY]
    raise KeyError(f"{getattr(cls_or_obj, '__name__', type(cls_or_obj).__name__)} has no bounded field {name!r}")


def bounded_fields(cls_or_obj: Any) -> dict[str, Bounds]:
    """Every bounded field of a parameter dataclass, by name, in declaration order."""
    return {f.name: f.metadata[_KEY] for f in dataclasses.fields(cls_or_obj) if _KEY in f.metadata}


def default_of(cls: Any, name: str) -> Any:
    """The declared default of field ``name`` of a dataclass."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            if f.default is not dataclasses.MISSING:
                return f.default
            if f.default_factory is not dataclasses.MISSING:
                return f.default_factory()
    raise KeyError(f"{cls.__name__} has no field {name!r} with a default")


def check_bounds(obj: Any, label: str = "") -> None:
    """Raise :class:`ParameterError` naming the first bounded field of ``obj`` out of its range."""
    for name, b in bounded_fields(obj).items():
        value = getattr(obj, name)
        if not b.contains(value):
            kind = "an integer" if b.integer else "finite and"
            raise ParameterError(f"{label}{name} must be {kind} in {b.describe()}, got {value!r}")
