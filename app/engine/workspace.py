"""Checks of where things may be in the arm's plane, beyond what each library dataclass checks alone.

A wall is a half-plane (:class:`cmp.contact.Wall`): the side its normal points to is free, the
other is solid. A wall with the arm's base on its solid side, or closer than :data:`BASE_CLEARANCE`
to it, would push on a link that cannot move away: the simulation would explode or stall, and no
learning could follow. Such a wall is refused before it is installed.
"""

from __future__ import annotations

import numpy as np

from cmp.contact import Wall
from cmp.errors import ParameterError

BASE = (0.0, 0.0)  # [m], the arm's base (first point of cmp.arm.PlanarArm.points)
BASE_CLEARANCE = 0.05  # [m], least distance from the wall to the base, on the free side
MAX_COORDINATE = 10.0  # [m], |x| and |y| of anything placed in the plane (REST and viewer)


def base_distance(wall: Wall) -> float:
    """Signed distance [m] of the base from the wall: positive on the free side."""
    return float(np.dot(np.asarray(BASE) - np.asarray(wall.point), np.asarray(wall.normal)))


def check_wall_clear_of_base(wall: Wall) -> None:
    """ParameterError unless the wall's point is within ±MAX_COORDINATE and the base is on the
    wall's free side by at least BASE_CLEARANCE (viewer input reaches here without pydantic)."""
    if np.abs(np.asarray(wall.point)).max() > MAX_COORDINATE:
        raise ParameterError(f"the wall point {list(wall.point)} must be within ±{MAX_COORDINATE} m")
    d = base_distance(wall)
    if d < BASE_CLEARANCE:
        where = f"{-d:.3f} m inside its solid side" if d < 0 else f"only {d:.3f} m from it"
        raise ParameterError(
            f"the wall (point {list(np.round(wall.point, 3))}, normal {list(np.round(wall.normal, 3))}) "
            f"passes through the arm's base: the base (0, 0) is {where}; the base must be on the wall's "
            f"free side (where the normal points), at least {BASE_CLEARANCE} m away"
        )
