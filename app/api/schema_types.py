"""Constrained field types and the error body shared by every REST model (see :mod:`app.api.schemas`).

Numbers are strict (a JSON ``true`` is not a gain) and finite (``NaN`` and ``Infinity``, which
Python's JSON parser accepts, are refused with "Input should be a finite number"). Coordinates
are bounded to :data:`MAX_COORDINATE` so that no arithmetic downstream overflows.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field
from pydantic import Strict as StrictType

from app.engine.workspace import MAX_COORDINATE  # [m], |x| and |y| of targets, wall points, paths
from app.settings import Settings
from cmp.kernels import VonMisesBasis
from cmp.params import Bounds, bounds_of

MAX_ARRAY = 20000  # [-], longest array accepted anywhere (a demonstration's points, a DMP's rows)
MAX_KERNELS = int(bounds_of(VonMisesBasis, "n").hi)  # [-], the library's limit on kernels of a basis
MAX_TARGETS = int(bounds_of(Settings, "n_targets").hi)  # [-], targets of one lab

Finite = Annotated[float, StrictType(), Field(allow_inf_nan=False)]
Coordinate = Annotated[float, StrictType(), Field(allow_inf_nan=False, ge=-MAX_COORDINATE, le=MAX_COORDINATE)]
Point = Annotated[list[Coordinate], Field(min_length=2, max_length=3)]
"""A point of the robot's task space [m]: 2 numbers on the planar arm, 3 on a 3-D robot (the
engine says which it needs: ``GET /api/state`` robot.task_dim)."""


def _json_integer(v: Any) -> Any:
    """A JSON integer as JSON Schema means it (3 or 3.0), never a boolean or a string."""
    if isinstance(v, bool | str):
        raise ValueError("Input should be a JSON integer, not a boolean or a string")
    return v


Count = Annotated[int, BeforeValidator(_json_integer)]  # then pydantic's int: 3.0 is 3, 3.5 is refused
TargetIndex = Annotated[int, Field(ge=0, le=MAX_TARGETS - 1), BeforeValidator(_json_integer)]
AnyIndex = Annotated[int, Field(ge=0), BeforeValidator(_json_integer)]  # an index the engine checks (404 beyond)
"""A target's index, 0 to MAX_TARGETS - 1. Optional (``TargetIndex | None``) its bounds stay in the
OpenAPI schema's ``minimum``/``maximum``, which ``Count | None = Field(ge=..., le=...)`` would put
outside JSON Schema (as ``ge``/``le``: a fuzzer then sends 405 as valid)."""


def param(cls: Any, name: str, default: Any = None, description: str = "") -> Any:
    """A pydantic ``Field`` whose range, unit and description are those that the dataclass ``cls``
    declares for ``name`` (:mod:`cmp.params`): the schema restates no number."""
    return within(bounds_of(cls, name), default, description)


def within(b: Bounds, default: Any = None, description: str = "") -> Any:
    """A pydantic ``Field`` for a value in the range ``b``."""
    lo, hi = (int(b.lo), int(b.hi)) if b.integer else (b.lo, b.hi)
    unit = f" [{b.unit}]" if b.unit else ""
    text = f"{description or b.doc}{unit}"
    if b.lo_open:
        return Field(default, gt=lo, le=hi, description=text)
    return Field(default, ge=lo, le=hi, description=text)


class Strict(BaseModel):
    """Base of every request body: unknown fields and non-finite numbers are refused."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class ErrorBody(BaseModel):
    """Every error reply: ``message`` says what is wrong and what is allowed; ``detail`` is
    pydantic's list of errors for a validation error, else the message again."""

    message: str
    detail: Any = None


ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    code: {"model": ErrorBody, "description": text}
    for code, text in {
        400: "a body that cannot be parsed (not UTF-8 JSON) or an invalid Content-Length",
        401: "a write without the token, when the lab listens beyond localhost",
        404: "no such target (an index beyond the lab's targets), iteration or library entry",
        409: "a valid change that the lab's present state forbids (the message says why)",
        413: "request body larger than the limit",
        422: "invalid input: the message says what is wrong and what is allowed",
        503: "the engine is not running",
        504: "the engine did not answer in time",
    }.items()
}
