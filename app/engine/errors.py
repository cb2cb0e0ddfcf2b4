"""How the engine says that a command could not be applied: the lab stopped or failed (the
engine's faults), a target that does not exist (HTTP 404), or a change that is valid alone but not
on the lab's present state (HTTP 409). The last two are :class:`cmp.errors.ParameterError`, so that
everything that handles a refused change handles them."""

from __future__ import annotations

from cmp.errors import CMPError, ParameterError


class EngineStopped(RuntimeError):
    """The engine thread is not running: commands cannot be applied."""


class EngineFault(RuntimeError):
    """The engine failed while applying a command or learning (a bug, not invalid input); the
    state says ``status: "error"`` with the same message until Start or Reset."""


VALIDATION_ERRORS = (ValueError, CMPError)  # a command's invalid input: the caller's 422


class NoSuchTarget(ParameterError):
    """A target index beyond the lab's targets (their number changes at run time)."""


class Conflict(ParameterError):
    """A valid change that the lab's present state forbids (a factor that takes a scale out of its range)."""


def check_target(j: int, n_targets: int, what: str = "target") -> int:
    """j, or NoSuchTarget unless 0 <= j < n_targets."""
    if not 0 <= j < n_targets:
        raise NoSuchTarget(f"there is no {what} {j}: the lab has {n_targets} targets (0 to {n_targets - 1})")
    return j
