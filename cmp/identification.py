"""The robot's inertial parameters identified from torques along motions: the rigid-body model's
own numbers, learned back from what the TPs learned.

Inverse dynamics is linear in the inertial parameters (Atkeson, An & Hollerbach [Atkeson1986]_):

    tau = Y(q, q', q'') pi + armature q''          pi = (m, m c, I) of every body, 10 each

with Pinocchio's joint-torque regressor Y (:func:`pinocchio.computeJointTorqueRegressor`; the
armature is the model's, not identified). Given torques along motions, :func:`identify` is the
least-squares pi with a ridge toward the model's own pi_0 (what the data do not determine stays at
the model), each parameter measured against its body's own scale (mass m, m r and m r^2 with r the
body's radius of gyration), so that the ridge weighs relative deviations alike:

    min_pi ||Y pi - tau'||^2 + mu ||Y S||^2 / p  ||S^-1 (pi - pi_0)||^2,   tau' = tau - armature q''

mu (``ridge``) is relative to the data: 1e-4 leaves the model where the data are silent and lets
them move it where they speak (the generalisation's first tries are the same to 0.01 mm from 1e-6
to 1e-4, within 0.15 mm at 1e-2).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from cmp.errors import ParameterError
from cmp.robot import Robot

RIDGE = 1e-4
"""[-], the default ridge mu, relative to the regressor's scale (module docstring)."""


def inertial_parameters(robot: Robot) -> np.ndarray:
    """pi_0: the model's inertial parameters, 10 per body (Pinocchio's order), shape (10 n_bodies,)."""
    m = robot.model
    return np.concatenate([m.inertias[j].toDynamicParameters() for j in range(1, m.njoints)])


def regressor(robot: Robot, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Y stacked along a motion: (K n, 10 n_bodies) for q, v, a of shape (K, n)."""
    model = robot.model
    data = model.createData()
    return np.vstack([pin.computeJointTorqueRegressor(model, data, qk, vk, ak).copy() for qk, vk, ak in zip(q, v, a)])


def torques(robot: Robot, parameters: np.ndarray, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Inverse dynamics with inertial parameters ``parameters`` along a motion [N m], (K, n):
    RNEA of a model with those parameters (the robot's own give ``robot.inverse_dynamics``)."""
    n = robot.n
    armature = np.asarray(robot.model.armature, float)
    return (regressor(robot, q, v, a) @ parameters).reshape(len(q), n) + armature * np.asarray(a)


def _scales(robot: Robot, pi0: np.ndarray) -> np.ndarray:
    """Each parameter's own scale: per body m, m r (first moments) and m r^2 (inertias), r the
    body's radius of gyration about its centre of mass (floors for massless bodies)."""
    out = []
    for j in range(1, robot.model.njoints):
        inertia = robot.model.inertias[j]
        m = max(float(inertia.mass), 1e-6)
        r = max(float(np.sqrt(np.trace(inertia.inertia) / (2.0 * m))), 1e-3)
        out.append(np.r_[m, [m * r] * 3, [m * r * r] * 6])
    s = np.concatenate(out)
    return np.maximum(s, 1e-6 * s.max())


def identify(
    robot: Robot,
    motions: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
    measured: Sequence[np.ndarray],
    ridge: float = RIDGE,
) -> np.ndarray:
    """pi from torques ``measured`` (K, n) along ``motions`` (q, v, a, each (K, n)), by the ridge
    least squares of the module docstring toward the robot's own parameters."""
    if len(motions) != len(measured) or not motions:
        raise ParameterError(f"identification needs motions and their torques, got {len(motions)} and {len(measured)}")
    if not (np.isfinite(ridge) and ridge > 0):
        raise ParameterError(f"ridge must be finite and positive, got {ridge!r}")
    pi0 = inertial_parameters(robot)
    armature = np.asarray(robot.model.armature, float)
    Y = np.vstack([regressor(robot, q, v, a) for q, v, a in motions])
    lacking = [np.asarray(t, float) - armature * np.asarray(a) for (_, _, a), t in zip(motions, measured)]
    tau = np.concatenate([t.ravel() for t in lacking])
    if not np.all(np.isfinite(tau)):
        raise ParameterError("identification needs finite torques")
    S = _scales(robot, pi0)
    YS = Y * S
    weight = np.sqrt(ridge) * np.linalg.norm(YS) / np.sqrt(len(pi0))
    A = np.vstack([YS, weight * np.eye(len(pi0))])
    b = np.concatenate([tau - Y @ pi0, np.zeros(len(pi0))])
    return pi0 + S * np.linalg.lstsq(A, b, rcond=None)[0]


__all__ = ["RIDGE", "identify", "inertial_parameters", "regressor", "torques"]
