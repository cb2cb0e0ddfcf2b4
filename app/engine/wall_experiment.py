"""The collision test of Fig. 3 (right) on the lab's current CMP, run outside the engine thread.

The engine hands over a :class:`WallSetup` of copies (parameters, weights, the DMP, which the
lab never mutates) of one target's CMP as learned after a given iteration, with the arm's
current dynamics (inertia and mass scales, gravity) and the current gains; this module builds its
own arm (its own ``pin.Data``) and runs the library's :func:`cmp.wall_test.collision_test`: the
CMP in free space, the softest high-gain controller that tracks at least as well, then both
against the same wall. The reply says which iteration, target and conditions it used, and warns
when they make the comparison mean something else (a TP learned against the wall, or none).

The high-gain baseline's gains are the library's search, never the user's: when that search
fails (no stable baseline tracks as well, or its trial gains leave their bounds) the reply
still has the CMP's runs, ``high_gain`` is null and ``baseline_error`` says why, in words that
do not present the baseline's trial gains as the user's.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from cmp.arm import ArmParams
from cmp.contact import Wall
from cmp.controller import Gains
from cmp.errors import ParameterError
from cmp.execution import Execution
from cmp.learning import CMPParams, CompliantMovementPrimitive
from cmp.params import bounded, check_bounds
from cmp.periodic_dmp import PeriodicDMP
from cmp.robots import RobotParams, make_robot
from cmp.simulation import SimParams
from cmp.torque_primitive import TorquePrimitive, TPParams
from cmp.wall_test import check_clear_at_start, collision_test, wall_across_path


def _as_in(cls: Any, name: str) -> Any:
    """A dataclass field with the default and range of field ``name`` of ``cls``."""
    f = next(f for f in fields(cls) if f.name == name)
    return field(default=f.default, metadata=f.metadata)


@dataclass(frozen=True)
class WallTest:
    """The wall of the collision test: across the reach at ``fraction``, as stiff and damped as a
    :class:`cmp.contact.Wall` may be (the same defaults and ranges)."""

    fraction: float = bounded(0.6, 0.05, 0.95, "", "the wall's place along the reach from y0 to the target")
    stiffness: float = _as_in(Wall, "stiffness")  # [N/m]
    damping: float = _as_in(Wall, "damping")  # [N s/m]

    def __post_init__(self) -> None:
        check_bounds(self, "wall test: ")


@dataclass(frozen=True, eq=False)
class WallSetup:
    """Copies of everything one target's collision test needs."""

    target: int
    goal: tuple[float, ...]  # [m], 2 or 3 numbers
    arm: ArmParams
    dmp: PeriodicDMP
    tp_params: TPParams
    tp_w: np.ndarray
    tp_P: np.ndarray
    gains: Gains
    sim: SimParams
    q0: np.ndarray
    robot: RobotParams = RobotParams()  # which robot; ``arm`` its dynamics conditions
    robot_state: dict[str, Any] = field(default_factory=dict)  # the robot as GET /api/state says it
    iteration: int = 0  # completed iterations: the TP is the one learned after this one
    learned_with_wall: int = 0  # how many of those iterations ran with the lab's wall on
    on_path: int = 0  # how many of them learned on this DMP (a demonstration or a move starts again)


def _summary(ex: Execution) -> dict[str, Any]:
    f = np.linalg.norm(ex.force, axis=1)
    return {
        "impulse_Ns": ex.impulse,
        "max_force_N": float(f.max()) if len(f) else 0.0,
        "rms_error_m": ex.rms_error,
        "diverged": ex.diverged,
        "t": ex.t.tolist(),
        "force": ex.force.tolist(),
    }


def conditions(setup: WallSetup) -> dict[str, Any]:
    """What the test runs on, as the reply and the panel say it (target 0-based, as the API's)."""
    g, a = setup.gains, setup.arm
    return {
        "iteration": setup.iteration,
        "target": setup.target,
        "goal": list(setup.goal),
        "robot": setup.robot_state
        or {"inertia_scale": a.inertia_scale, "mass_scale": a.mass_scale, "gravity": a.gravity},
        "gains": {"kp": g.kp, "kd": g.kd, "ki": g.ki, "kn": g.kn},
        "learned_with_wall_iterations": setup.learned_with_wall,
        "learned_on_this_path_iterations": setup.on_path,
    }


def warnings(setup: WallSetup) -> list[str]:
    """Why the comparison may not measure compliance against a rigid controller."""
    out = []
    if setup.learned_with_wall:
        out.append(
            f"the CMP was learned with the wall present ({setup.learned_with_wall} of its "
            f"{setup.iteration} iterations, none that touched it: those are not learned from), so the "
            "wall was foreseeable to it; for an unforeseen contact Reset TP and learn without the wall first"
        )
    if setup.iteration == 0:
        out.append("nothing is learned yet (iteration 0): the CMP is the low-gain feedback alone")
    elif setup.on_path == 0:
        out.append(
            "the TP has not learned this path yet (its DMP changed after the last iteration, by a "
            "demonstration or a moved target): it pushes the torques of another movement. Step first"
        )
    return out


def _wall(setup: WallSetup, test: WallTest) -> Wall:
    return wall_across_path(setup.dmp.y0, setup.goal, test.fraction, stiffness=test.stiffness, damping=test.damping)


def run_wall_experiment(setup: WallSetup, test: WallTest) -> dict[str, Any]:
    """CMP against high gain on a wall across the reach; the result as JSON-able data."""
    arm = make_robot(setup.robot, setup.arm)
    tp = TorquePrimitive(arm.n, setup.tp_params)
    tp.set_state(setup.tp_w, setup.tp_P)
    cmp_ = CompliantMovementPrimitive(setup.dmp, arm.n, CMPParams(setup.gains, setup.tp_params, setup.sim), tp=tp)
    head = {"target": setup.target, "conditions": conditions(setup), "warnings": warnings(setup)}
    check_clear_at_start(_wall(setup, test), arm, setup.q0)  # a 422: the wall is not unforeseen
    try:
        r = collision_test(cmp_, arm, setup.q0, setup.goal, test.fraction, test.stiffness, test.damping)
    except ParameterError as exc:  # the baseline search (the user's values were validated before)
        wall = _wall(setup, test)
        cmp_free, cmp_wall = cmp_.execute(arm, setup.q0), cmp_.execute(arm, setup.q0, wall=wall)
        return {
            **head,
            "wall": _wall_json(wall),
            "cmp": {**_summary(cmp_wall), "free_rms_error_m": cmp_free.rms_error},
            "high_gain": None,
            "baseline_error": (
                "no high-gain baseline to compare with: the search for the softest stiff feedback that "
                f"tracks as well as the CMP ({cmp_free.rms_error * 1e3:.2f} mm RMS) found none at its "
                f"trial gains (the library said: {exc}). Those are the baseline's gains, not yours."
            ),
            "impulse_ratio": None,
        }
    gains_hg = r.high_gain_gains
    return {
        **head,
        "wall": _wall_json(r.wall),
        "cmp": {**_summary(r.cmp), "free_rms_error_m": r.cmp_free.rms_error},
        "high_gain": {
            **_summary(r.high_gain),
            "free_rms_error_m": r.high_gain_free.rms_error,
            "gains": {"kp": gains_hg.kp, "kd": gains_hg.kd, "ki": gains_hg.ki, "kn": gains_hg.kn},
        },
        "baseline_error": None,
        "impulse_ratio": r.ratio,
    }


def _wall_json(wall) -> dict[str, Any]:
    return {
        "point": list(wall.point),
        "normal": list(wall.normal),
        "stiffness": wall.stiffness,
        "damping": wall.damping,
    }
