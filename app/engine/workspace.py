"""Checks of where things may be in the arm's plane, beyond what each library dataclass checks alone.

A wall is a half-plane (:class:`cmp.contact.Wall`): the side its normal points to is free, the
other is solid. A wall with the arm's base on its solid side, or closer than :data:`BASE_CLEARANCE`
to it, would push on a link that cannot move away: the simulation would explode or stall, and no
learning could follow. Such a wall is refused before it is installed, and so is one stiffer than
the physics step integrates stably (:func:`max_wall_stiffness`). A target in the singular region
near the base is refused too (:func:`min_target_distance`).
"""

from __future__ import annotations

import numpy as np

from app.engine.errors import Conflict
from cmp.arm import ArmParams
from cmp.contact import Wall
from cmp.errors import ParameterError
from cmp.robot import Robot
from cmp.simulation import SimParams

BASE = (0.0, 0.0)  # [m], the arm's base (first point of cmp.arm.PlanarArm.points)
BASE_CLEARANCE = 0.05  # [m], least distance from the wall to the base, on the free side
MAX_COORDINATE = 10.0  # [m], |x| and |y| of anything placed in the plane (REST and viewer)


def base_distance(wall: Wall, base: tuple[float, ...] = BASE) -> float:
    """Signed distance [m] of the base from the wall: positive on the free side."""
    return float(np.dot(np.asarray(base) - np.asarray(wall.point), np.asarray(wall.normal)))


def check_wall_clear_of_base(wall: Wall, base: tuple[float, ...] = BASE) -> None:
    """ParameterError unless the wall's point is within ±MAX_COORDINATE and the base (the first
    joint's origin; the planar arm's is (0, 0)) is on the wall's free side by at least
    BASE_CLEARANCE (viewer input reaches here without pydantic)."""
    if np.abs(np.asarray(wall.point)).max() > MAX_COORDINATE:
        raise ParameterError(f"the wall point {list(wall.point)} must be within ±{MAX_COORDINATE} m")
    d = base_distance(wall, base)
    if d < BASE_CLEARANCE:
        where = f"{-d:.3f} m inside its solid side" if d < 0 else f"only {d:.3f} m from it"
        raise ParameterError(
            f"the wall (point {np.round(wall.point, 3).tolist()}, normal {np.round(wall.normal, 3).tolist()}) "
            f"passes through the arm's base: the base {_point(base)} is {where}; the base must be on the wall's "
            f"free side (where the normal points), at least {BASE_CLEARANCE} m away"
        )


def _point(p: tuple[float, ...]) -> str:
    """(0, 0) as the messages always wrote the planar arm's base; (0, 0, 0.333) a 3-D one."""
    return "(" + ", ".join(f"{x:g}" for x in p) + ")"


# --- the singular region near the base ------------------------------------------------------------
def min_target_distance(arm: ArmParams) -> float:
    """Least distance [m] of a target from the base: half a link.

    Closer in, the arm folds over its base and the hand lies almost on the first joint's axis:
    turning the whole arm about the base then barely moves the hand (the first column of the
    Jacobian has the length of the hand's distance from the base), so a motion the controller
    leaves free in the null space spins the joints up without bound (a target at the base was
    seen to diverge at 153 rad/s). Half a link keeps that lever at least ``link_length / 2``.
    """
    return 0.5 * arm.link_length


# --- walls the physics integrates stably ----------------------------------------------------------
STABILITY_MARGIN = 0.5  # [-], of the stiffness 4 m / h^2 at which the explicit integrator goes unstable


def contact_mass(arm: ArmParams) -> float:
    """Effective mass [kg] of the lightest body at the hand: the last link turning about its own
    joint, struck at its tip, ``I_com / l^2 + m c^2`` (a slender rod: m / 3)."""
    return arm.rotational_inertia / arm.link_length**2 + arm.mass * arm.com_ratio**2


def max_wall_stiffness(arm: ArmParams, sim: SimParams) -> float:
    """Stiffest wall [N/m] the physics step ``h`` integrates stably: the contact spring on the
    contact mass m oscillates at sqrt(k / m); semi-implicit Euler needs h < 2 sqrt(m / k), that
    is k < 4 m / h^2, and :data:`STABILITY_MARGIN` keeps half of that: k <= 2 m / h^2."""
    return STABILITY_MARGIN * 4.0 * contact_mass(arm) / sim.h**2


def robot_contact_mass(robot: Robot, q: np.ndarray) -> float:
    """The contact mass [kg] of any robot at posture q: the lightest effective mass at a contact
    point (:meth:`cmp.robot.Robot.link_tips`), 1 / lambda_max(J_i M^-1 J_i^T) over the points i
    and directions (all joints free: a little lighter than :func:`contact_mass`, which takes the
    planar arm's last link alone; 0.30 against 0.33 kg at the paper's start)."""
    Mi = np.linalg.inv(robot.mass_matrix(q))
    tips = robot.link_tips(np.asarray(q, float)[None])[0]
    worst = max(float(np.linalg.eigvalsh(J @ Mi @ J.T).max()) for J in robot.tip_jacobians_at(tips, q))
    return 1.0 / worst


def check_wall_stiffness(stiffness: float, arm: ArmParams, sim: SimParams, mass: float | None = None) -> None:
    """Conflict (a 409: the same wall fits the default arm, see the schema) if the wall is too
    stiff; ``mass``: the contact mass [kg] of a 3-D robot (:func:`robot_contact_mass`), else
    the planar arm's of ``arm``."""
    m = contact_mass(arm) if mass is None else mass
    k_max = STABILITY_MARGIN * 4.0 * m / sim.h**2
    if stiffness > k_max:
        raise Conflict(
            f"a wall of stiffness {stiffness:.4g} N/m is too stiff for the physics step of {sim.h * 1e3:g} ms: "
            f"at most {k_max:.4g} N/m for this arm: 2 m / h^2 with its contact mass m = {m:.3g} kg, "
            f"half the stiffness 4 m / h^2 at which the integration goes unstable"
        )
