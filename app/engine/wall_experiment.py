"""The collision test of Fig. 3 (right) on the lab's current CMP, run outside the engine thread.

The engine hands over a :class:`WallSetup` of copies (parameters, weights, the DMP, which the
lab never mutates); this module builds its own arm (its own ``pin.Data``) and runs the
library's :func:`cmp.experiments.collision_test`: the CMP in free space, the softest
high-gain controller that tracks at least as well, then both against the same wall.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from cmp.arm import ArmParams, PlanarArm
from cmp.contact import Wall
from cmp.controller import Gains
from cmp.experiments import collision_test
from cmp.learning import CMPParams, CompliantMovementPrimitive
from cmp.params import bounded, check_bounds
from cmp.periodic_dmp import PeriodicDMP
from cmp.simulation import Execution, SimParams
from cmp.torque_primitive import TorquePrimitive, TPParams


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
    goal: tuple[float, float]  # [m]
    arm: ArmParams
    dmp: PeriodicDMP
    tp_params: TPParams
    tp_w: np.ndarray
    tp_P: np.ndarray
    gains: Gains
    sim: SimParams
    q0: np.ndarray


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


def run_wall_experiment(setup: WallSetup, test: WallTest) -> dict[str, Any]:
    """CMP against high gain on a wall across the reach; the result as JSON-able data."""
    arm = PlanarArm(setup.arm)
    tp = TorquePrimitive(arm.n, setup.tp_params)
    tp.set_state(setup.tp_w, setup.tp_P)
    cmp_ = CompliantMovementPrimitive(setup.dmp, arm.n, CMPParams(setup.gains, setup.tp_params, setup.sim), tp=tp)
    r = collision_test(cmp_, arm, setup.q0, setup.goal, test.fraction, test.stiffness, test.damping)
    wall, cmp_wall, hg_wall, gains_hg = r.wall, r.cmp, r.high_gain, r.high_gain_gains
    return {
        "target": setup.target,
        "wall": {
            "point": list(wall.point),
            "normal": list(wall.normal),
            "stiffness": wall.stiffness,
            "damping": wall.damping,
        },
        "cmp": {**_summary(cmp_wall), "free_rms_error_m": r.cmp_free.rms_error},
        "high_gain": {
            **_summary(hg_wall),
            "free_rms_error_m": r.high_gain_free.rms_error,
            "gains": {"kp": gains_hg.kp, "kd": gains_hg.kd, "ki": gains_hg.ki, "kn": gains_hg.kn},
        },
        "impulse_ratio": r.ratio,
    }
