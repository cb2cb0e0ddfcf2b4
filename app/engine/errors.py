"""The lab's refusals that are not "invalid input": a target that does not exist (HTTP 404) and a
change that is valid alone but not on the lab's present state (HTTP 409). Both are
:class:`cmp.errors.ParameterError`, so that everything that handles a refused change handles them."""

from __future__ import annotations

from cmp.errors import ParameterError


class NoSuchTarget(ParameterError):
    """A target index beyond the lab's targets (their number changes at run time)."""


class Conflict(ParameterError):
    """A valid change that the lab's present state forbids (a factor that takes a scale out of its range)."""


def check_target(j: int, n_targets: int, what: str = "target") -> int:
    """j, or NoSuchTarget unless 0 <= j < n_targets."""
    if not 0 <= j < n_targets:
        raise NoSuchTarget(f"there is no {what} {j}: the lab has {n_targets} targets (0 to {n_targets - 1})")
    return j
