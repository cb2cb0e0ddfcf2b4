"""A wall: a half-plane (2-D) or half-space (3-D) with penalty (spring-damper) contact at the link
tips; for the planar arm a line in its plane, for a 3-D robot a plane anywhere.

A straight link penetrates a plane deepest at one of its ends, so contact points at every
link tip (the joints after the base and the end effector) catch both end-effector and link
contact. The force at a point of depth d along the wall normal n is

    F = max(0, k d + c d') n     for d > 0, else 0

(no adhesion: the damper may only push).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from cmp.errors import ParameterError
from cmp.params import bounded, check_bounds


@dataclass(frozen=True)
class Wall:
    """A wall through ``point`` whose unit ``normal`` points to the free side (both 2 or 3 numbers)."""

    point: tuple[float, ...] = (1.5, 1.5)  # [m]
    normal: tuple[float, ...] = (-1.0, 0.0)  # [-], normalised on construction
    stiffness: float = bounded(1e5, 0.0, 1e7, "N/m", "contact stiffness", lo_open=True, slider=(1e3, 5e5))
    damping: float = bounded(200.0, 0.0, 1e5, "N s/m", "contact damping", slider=(0.0, 2000.0))

    def __post_init__(self) -> None:
        p, n = np.asarray(self.point, float), np.asarray(self.normal, float)
        ok = p.shape == n.shape and p.shape in ((2,), (3,))
        if not ok or not (np.all(np.isfinite(p)) and np.all(np.isfinite(n))):
            raise ParameterError("wall point and normal must be finite vectors of 2 or 3 numbers, both alike")
        norm = float(np.hypot(*n)) if len(n) == 2 else float(np.linalg.norm(n))
        if norm < 1e-9:
            raise ParameterError("wall normal must not be zero")
        check_bounds(self, "wall ")
        object.__setattr__(self, "point", tuple(float(x) for x in p))
        object.__setattr__(self, "normal", tuple(float(x / norm) for x in n))

    @property
    def dim(self) -> int:
        """2 for a line in the planar arm's plane, 3 for a plane."""
        return len(self.point)

    @cached_property
    def _point(self) -> np.ndarray:  # the tuple as an array, made once (not a field: asdict sees tuples only)
        return np.array(self.point)

    @cached_property
    def _normal(self) -> np.ndarray:
        return np.array(self.normal)

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        """Distance of points (…, d) to the wall [m]: positive on the free side."""
        return (np.asarray(p) - self._point) @ self._normal

    def force(self, p: np.ndarray, p_dot: np.ndarray) -> np.ndarray:
        """Penalty force on points p (…, d) moving at p_dot [N], shape (…, d)."""
        return self.force_at(self.signed_distance(p), p_dot)

    def force_at(self, distance: np.ndarray, p_dot: np.ndarray) -> np.ndarray:
        """:meth:`force` on points at a known :meth:`signed_distance` (…) moving at p_dot (…, 2) [N]."""
        depth = -distance
        magnitude = np.where(
            depth > 0, np.maximum(0.0, self.stiffness * depth - self.damping * (p_dot @ self._normal)), 0.0
        )
        return magnitude[..., None] * self._normal


def impulse(force: np.ndarray, dt: float) -> float:
    """Force impulse integral |F| dt [N s] of a force series (K, d) sampled every dt."""
    return float(np.sum(np.linalg.norm(force, axis=-1)) * dt)
