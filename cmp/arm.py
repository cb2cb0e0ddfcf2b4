"""The N-link planar arm as a Pinocchio model built in code.

Revolute joints about the world z axis, links along their local x axis, the task space is the
end effector's (x, y) position in the plane. Forward dynamics is Pinocchio's ABA, inverse
dynamics its RNEA; nothing here writes dynamics by hand.

Each :class:`PlanarArm` owns one ``pinocchio.Data``; it must not be shared across threads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from cmp.errors import ParameterError
from cmp.params import bounded, check_bounds

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class ArmParams:
    """Geometry and inertia of the planar arm (all links alike).

    The two scales are the paper's "inertia parameter" and a harder variant: ``inertia_scale``
    multiplies each link's rotational inertia about its centre of mass; ``mass_scale`` makes
    each link heavier as a body of the same shape would be, multiplying its mass and its
    rotational inertia.
    """

    n_links: int = bounded(3, 2, 12, "", "number of links", integer=True)
    link_length: float = bounded(1.0, 0.05, 10.0, "m", "length of each link, Sec. 3")
    link_mass: float = bounded(1.0, 1e-3, 1e3, "kg", "mass of each link")
    com_ratio: float = bounded(0.5, 0.0, 1.0, "", "centre of mass at com_ratio x link_length along the link")
    link_inertia: float | None = None  # [kg m^2] about the CoM; None: slender rod m l^2 / 12
    inertia_scale: float = bounded(
        1.0, 1e-3, 1e3, "", "rotational inertia about the CoM x this (Sec. 3: x5)", slider=(0.1, 50.0)
    )
    mass_scale: float = bounded(1.0, 1e-3, 1e3, "", "mass and rotational inertia x this", slider=(0.1, 10.0))
    gravity: bool = False  # gravity -g * y_hat in the plane of motion (a vertical arm)
    g: float = bounded(9.81, 0.0, 100.0, "m/s^2", "gravitational acceleration")

    def __post_init__(self) -> None:
        check_bounds(self)
        if self.link_inertia is not None and not (np.isfinite(self.link_inertia) and 0 < self.link_inertia < 1e3):
            raise ParameterError(f"link_inertia must be in (0, 1000) kg m^2, got {self.link_inertia!r}")

    @property
    def mass(self) -> float:
        """Effective mass of one link [kg]."""
        return self.link_mass * self.mass_scale

    @property
    def rotational_inertia(self) -> float:
        """Effective rotational inertia of one link about its CoM [kg m^2]."""
        base = self.link_inertia if self.link_inertia is not None else self.link_mass * self.link_length**2 / 12
        return base * self.inertia_scale * self.mass_scale

    @property
    def reach(self) -> float:
        """Fully stretched length [m]."""
        return self.n_links * self.link_length


def build_model(params: ArmParams) -> pin.Model:
    """Pinocchio model: joints ``joint1..n``, frames ``tip1..n`` at each link's end, ``ee`` = tip n."""
    model = pin.Model()
    model.name = f"planar_{params.n_links}r"
    parent, l = 0, params.link_length
    inertia = pin.Inertia(
        params.mass, np.array([params.com_ratio * l, 0.0, 0.0]), np.eye(3) * params.rotational_inertia
    )
    for i in range(params.n_links):
        placement = pin.SE3(np.eye(3), np.array([l if i else 0.0, 0.0, 0.0]))
        jid = model.addJoint(parent, pin.JointModelRZ(), placement, f"joint{i + 1}")
        model.appendBodyToJoint(jid, inertia, pin.SE3.Identity())
        model.addFrame(
            pin.Frame(f"tip{i + 1}", jid, 0, pin.SE3(np.eye(3), np.array([l, 0.0, 0.0])), pin.FrameType.OP_FRAME)
        )
        parent = jid
    model.addFrame(pin.Frame("ee", parent, 0, pin.SE3(np.eye(3), np.array([l, 0.0, 0.0])), pin.FrameType.OP_FRAME))
    model.gravity = pin.Motion(np.array([0.0, -params.g if params.gravity else 0.0, 0.0]), np.zeros(3))
    return model


class PlanarArm:
    """Kinematics and dynamics of the planar arm through Pinocchio.

    Shapes: q, v, a, tau (n,); task positions y (2,); task Jacobian J (2, n).
    """

    def __init__(self, params: ArmParams | None = None):
        self.params = params or ArmParams()
        self.model = build_model(self.params)
        self.data = self.model.createData()
        self.n = self.model.nv
        self.ee = self.model.getFrameId("ee")
        self.tips = [self.model.getFrameId(f"tip{i + 1}") for i in range(self.n)]
        self._pools: dict[int, pin.ModelPool] = {}
        self._lower = np.tril_indices(self.n, -1)  # strictly below the diagonal
        self._support = np.tri(self.n, dtype=bool)  # [i, j]: joint j moves the tip of link i

    def with_params(self, **changes) -> PlanarArm:
        """A new arm (own model and data) with some parameters changed."""
        return PlanarArm(replace(self.params, **changes))

    # --- kinematics -------------------------------------------------------------------------
    def forward_kinematics(self, q: np.ndarray) -> np.ndarray:
        """End-effector position y [m], shape (2,)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.ee].translation[:2].copy()

    def points(self, q: np.ndarray) -> np.ndarray:
        """Base, joints and end effector in the plane [m], shape (n + 1, 2)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        out = np.zeros((self.n + 1, 2))
        for i, f in enumerate(self.tips, 1):
            out[i] = self.data.oMf[f].translation[:2]
        return out

    def points_along(self, qs: np.ndarray) -> np.ndarray:
        """:meth:`points` at each of K postures at once [m], shape (K, n + 1, 2).

        In closed form, since the chain is planar: joint i + 1 sits at the sum over k <= i of
        l (cos, sin)(q_1 + ... + q_k) (the model built above; tests compare it with Pinocchio).
        """
        qs = np.asarray(qs, float)
        angles = np.cumsum(qs, axis=1)
        steps = self.params.link_length * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
        out = np.zeros((len(qs), self.n + 1, 2))
        np.cumsum(steps, axis=1, out=out[:, 1:])
        return out

    def link_tips(self, qs: np.ndarray) -> np.ndarray:
        """The tip of every link at each of B postures qs (B, n) [m], shape (B, n, 2); the last
        is the end effector.

        Link k's orientation (cos, sin) is the rotation of link k - 1's by q_k, its tip that of
        link k - 1 plus l times the orientation: the very products and sums by which Pinocchio
        composes this model's placements, so the numbers are Pinocchio's to the last bit (a test
        holds it; numpy's complex product is not, its vector loops may fuse them), for a whole
        batch at once; one or two postures in Python floats, which cost a third of that there.
        """
        qs = np.asarray(qs, float)
        if qs.ndim == 2 and len(qs) <= 2:
            return np.array([self._link_tips_one(q) for q in qs.tolist()]).reshape(len(qs), self.n, 2)
        c, s = np.cos(qs), np.sin(qs)
        R = np.empty(qs.shape + (2,))  # (cos, sin) of each link's orientation
        R[..., 0, 0], R[..., 0, 1] = c[..., 0], s[..., 0]
        for k in range(1, self.n):
            C, S = R[..., k - 1, 0], R[..., k - 1, 1]
            R[..., k, 0] = C * c[..., k] - S * s[..., k]
            R[..., k, 1] = S * c[..., k] + C * s[..., k]
        R *= self.params.link_length
        return np.cumsum(R, axis=-2)

    def _link_tips_one(self, q: list[float]) -> list[tuple[float, float]]:
        """:meth:`link_tips` of one posture, the same operations on Python floats."""
        l, tips = self.params.link_length, []
        C, S, x, y = 1.0, 0.0, 0.0, 0.0
        for k, q_k in enumerate(q):
            c, s = math.cos(q_k), math.sin(q_k)
            C, S = (c, s) if k == 0 else (C * c - S * s, S * c + C * s)
            x, y = (C * l, S * l) if k == 0 else (x + C * l, y + S * l)
            tips.append((x, y))
        return tips

    def tip_jacobians_at(self, tips: np.ndarray) -> np.ndarray:
        """The Jacobians (n, 2, n) of every link tip at one posture from its :meth:`link_tips` (n, 2).

        Column j of tip i is z x (t_i - p_j) = (p_j,y - t_i,y, t_i,x - p_j,x) for a joint j <= i
        (joint j at the tip of link j - 1, the first at the origin) and 0 for the others:
        Pinocchio's frame Jacobians in the world-aligned frame, to the last bit (a test holds it).
        """
        joints = np.concatenate([np.zeros((1, 2)), tips[:-1]])
        Js = np.empty((self.n, 2, self.n))
        Js[:, 0] = np.where(self._support, joints[None, :, 1] - tips[:, None, 1], 0.0)
        Js[:, 1] = np.where(self._support, tips[:, None, 0] - joints[None, :, 0], 0.0)
        return Js

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Task Jacobian dy/dq, shape (2, n)."""
        return pin.computeFrameJacobian(self.model, self.data, q, self.ee, _LWA)[:2].copy()

    def position_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End-effector position y and task Jacobian J at q: the numbers of :meth:`task_state`
        from the one frame's pass (a fifth of its cost)."""
        J = pin.computeFrameJacobian(self.model, self.data, q, self.ee, _LWA)[:2].copy()
        return pin.updateFramePlacement(self.model, self.data, self.ee).translation[:2].copy(), J

    def task_state(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """End-effector position y, velocity y' = J v and Jacobian J in one kinematic pass."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        J = pin.getFrameJacobian(self.model, self.data, self.ee, _LWA)[:2]
        return self.data.oMf[self.ee].translation[:2].copy(), J @ v, J.copy()

    def jacobian_time_variation(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """dJ/dt of the task Jacobian at (q, v), shape (2, n) (Pinocchio's frame Jacobian time variation)."""
        pin.computeJointJacobiansTimeVariation(self.model, self.data, q, v)
        pin.updateFramePlacements(self.model, self.data)
        return pin.getFrameJacobianTimeVariation(self.model, self.data, self.ee, _LWA)[:2].copy()

    @property
    def kinematics_key(self) -> tuple:
        """What fixes the arm's kinematics (not its inertia): equal keys, equal joint paths."""
        return (self.params.n_links, self.params.link_length)

    def tip_jacobians(self) -> list[np.ndarray]:
        """Jacobians (2, n) of every link tip, valid after :meth:`task_state` or :meth:`points`
        followed by ``computeJointJacobians`` on the same q."""
        return [pin.getFrameJacobian(self.model, self.data, f, _LWA)[:2] for f in self.tips]

    def task_acceleration(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """End-effector acceleration y'' = J a + J' v [m/s^2], shape (2,)."""
        pin.forwardKinematics(self.model, self.data, q, v, a)
        acc = pin.getFrameClassicalAcceleration(self.model, self.data, self.ee, _LWA)
        return acc.linear[:2].copy()

    def inverse_kinematics(
        self, y: ArrayLike, q_seed: ArrayLike, tol: float = 1e-10, max_iter: int = 200
    ) -> np.ndarray:
        """Joint angles placing the end effector at y, by damped least squares from q_seed."""
        y = np.asarray(y, float)
        if np.linalg.norm(y) > self.params.reach * (1 - 1e-6):
            raise ParameterError(f"point {y.tolist()} is out of reach ({self.params.reach} m)")
        q = np.array(q_seed, float)
        for _ in range(max_iter):
            err = y - self.forward_kinematics(q)
            if np.linalg.norm(err) < tol:
                return q
            J = self.jacobian(q)
            q = q + J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(2), err)
        raise ParameterError(f"inverse kinematics did not converge for {y.tolist()}")

    # --- dynamics -------------------------------------------------------------------------
    def model_pool(self, size: int) -> pin.ModelPool:
        """A pool of ``size`` model/data pairs for batched ABA (``pinocchio.abaInParallel``)."""
        if size not in self._pools:
            self._pools[size] = pin.ModelPool(self.model, size)
        return self._pools[size]

    def forward_dynamics(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Joint accelerations by Pinocchio's ABA, shape (n,)."""
        return pin.aba(self.model, self.data, q, v, tau).copy()

    def inverse_dynamics(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Joint torques by Pinocchio's RNEA [N m], shape (n,)."""
        return pin.rnea(self.model, self.data, q, v, a).copy()

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Joint-space inertia M(q) by CRBA, shape (n, n), symmetric."""
        M = pin.crba(self.model, self.data, q).copy()  # its upper triangle
        M[self._lower] = M.T[self._lower]
        return M

    def energy(self, q: np.ndarray, v: np.ndarray) -> float:
        """Kinetic plus potential energy [J]."""
        return float(
            pin.computeKineticEnergy(self.model, self.data, q, v) + pin.computePotentialEnergy(self.model, self.data, q)
        )
