"""A robot arm: any fixed-base Pinocchio model with an end-effector frame.

The task space is the end effector's position, its first ``d`` world coordinates: (x, y) for
the planar arm (:class:`cmp.arm.PlanarArm`, which adds closed forms of its own), (x, y, z) for a
3-D arm (:mod:`cmp.robots` loads the shipped URDFs). Every equation downstream (the DMP per task
dimension, Eq. 8 with J# of the d x n Jacobian, Eqs. 9-10 per joint) works for any n >= d.
Forward dynamics is Pinocchio's ABA, inverse dynamics its RNEA; nothing here writes dynamics by
hand.

Contact points (:meth:`Robot.link_tips`) are the origins of the joints after the first and the
end effector: the links as straight segments between them, as for the planar arm.

Each :class:`Robot` owns one ``pinocchio.Data``; it must not be shared across threads.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from cmp.errors import ParameterError

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class Drawing:
    """What a viewer needs to draw a robot as itself: its URDF, where ``package://`` paths
    resolve, and the names of the model's joints in configuration order (None: no URDF; the
    viewer draws the links as segments between :meth:`Robot.points`)."""

    urdf: str | None = None
    package_dirs: tuple[str, ...] = ()
    joint_names: tuple[str, ...] = ()
    locked: tuple[tuple[str, float], ...] = ()  # joints fixed for reaching, at these positions


_REVOLUTE = {"JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"}
"""Pinocchio's 1-DoF revolute joints (a continuous joint has nq 2, which :class:`Robot` refuses)."""


def frame_id(model: pin.Model, name: str) -> int:
    """The id of the frame called ``name``; where a URDF gives a body and a joint the same name
    (Unitree's Z1 does), the body's (then an operational frame's, a fixed joint's, any)."""
    matches = [i for i, f in enumerate(model.frames) if f.name == name]
    if not matches:
        raise ParameterError(f"no frame {name!r} in the model")
    order = (pin.FrameType.BODY, pin.FrameType.OP_FRAME, pin.FrameType.FIXED_JOINT)
    return min(matches, key=lambda i: order.index(model.frames[i].type) if model.frames[i].type in order else 3)


class Robot:
    """Kinematics and dynamics of a fixed-base arm through Pinocchio.

    Shapes: q, v, a, tau (n,); task positions y (d,); task Jacobian J (d, n).

    Args:
        model: the plant (its inertias are what the simulation integrates).
        ee_frame: the end-effector frame's name.
        task_dim: d, 2 (a planar arm in its plane) or 3.
        name: the robot's name (``planar3``, ``panda``, a URDF's file name).
        gravity_model: the model whose g(q) a gravity-compensating controller adds (the robot's
            own controller knows its nominal model, not a payload); None: no compensation.
        drawing: how a viewer draws it.
        kinematics_key: what fixes the kinematics (equal keys, equal joint paths).
    """

    def __init__(
        self,
        model: pin.Model,
        ee_frame: str,
        task_dim: int,
        name: str,
        gravity_model: pin.Model | None = None,
        drawing: Drawing | None = None,
        kinematics_key: tuple | None = None,
    ):
        if not model.existFrame(ee_frame):
            raise ParameterError(f"end-effector frame {ee_frame!r} is not in the model {name!r}")
        if task_dim not in (2, 3):
            raise ParameterError(f"task dimension must be 2 or 3, got {task_dim!r}")
        if model.nq != model.nv:
            raise ParameterError(f"{name!r}: only revolute and prismatic joints are supported (nq != nv)")
        if model.nv < task_dim:
            raise ParameterError(f"{name!r} has {model.nv} joints, fewer than the task's {task_dim} dimensions")
        self.model, self.name, self.d = model, name, task_dim
        self.data = model.createData()
        self.n = model.nv
        self.ee = frame_id(model, ee_frame)
        self.ee_frame = ee_frame
        self.tips = self._contact_frames()
        self._reach: np.ndarray | None = None
        self.gravity_model = gravity_model
        self._gravity_data = gravity_model.createData() if gravity_model is not None else None
        self.drawing = drawing or Drawing()
        self._key = kinematics_key if kinematics_key is not None else (name, model.nq)
        self._pools: dict[int, pin.ModelPool] = {}
        self._lower = np.tril_indices(self.n, -1)  # strictly below the diagonal
        self.joint_names = tuple(model.names[1:])
        # [rad] (or m); +-inf where the model sets none (Pinocchio's default is +-max double)
        lower, upper = np.array(model.lowerPositionLimit, float), np.array(model.upperPositionLimit, float)
        self.position_lower = np.where(lower > -1e30, lower, -np.inf)
        self.position_upper = np.where(upper < 1e30, upper, np.inf)
        effort = np.array(model.effortLimit, float)
        self.effort_limit = np.where((effort > 0) & (effort < 1e30), effort, np.inf)  # [N m]; inf: none

    def _contact_frames(self) -> list[int]:
        """Frame ids of the contact points: a frame at each joint after the first, then the end
        effector (added to the model once; the planar arm's tip frames are the same points)."""
        ids = []
        for j in range(2, self.model.njoints):
            name = f"contact_{self.model.names[j]}"
            if not self.model.existFrame(name):
                self.model.addFrame(pin.Frame(name, j, 0, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
                self.data = self.model.createData()
            ids.append(self.model.getFrameId(name))
        return ids + [self.ee]

    def __getstate__(self) -> dict:
        """A robot pickles (to a worker process, say) without its ModelPools, which Pinocchio cannot
        pickle; :meth:`model_pool` makes them again where they are asked for."""
        state = self.__dict__.copy()
        state["_pools"] = {}
        return state

    @property
    def kinematics_key(self) -> tuple:
        """What fixes the arm's kinematics (not its inertia): equal keys, equal joint paths."""
        return self._key

    def with_params(self, **changes) -> Robot:
        """A new robot with some dynamics conditions (:class:`cmp.arm.ArmParams`) changed; a bare
        model has none to change (the planar arm and URDF robots do)."""
        raise ParameterError(f"{self.name!r} is a bare model: its dynamics conditions cannot be changed")

    @property
    def compensates_gravity(self) -> bool:
        """Whether the controller adds the nominal model's g(q) (:meth:`gravity_torques`)."""
        return self.gravity_model is not None

    # --- kinematics -------------------------------------------------------------------------
    def forward_kinematics(self, q: np.ndarray) -> np.ndarray:
        """End-effector position y [m], shape (d,)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.ee].translation[: self.d].copy()

    def points(self, q: np.ndarray) -> np.ndarray:
        """Base, contact points (joints after the first) and end effector [m], (len(tips) + 1, d)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        out = np.zeros((len(self.tips) + 1, self.d))
        out[0] = self.data.oMi[1].translation[: self.d]
        for i, f in enumerate(self.tips, 1):
            out[i] = self.data.oMf[f].translation[: self.d]
        return out

    def points_along(self, qs: np.ndarray) -> np.ndarray:
        """:meth:`points` at each of K postures [m], shape (K, len(tips) + 1, d)."""
        return np.array([self.points(q) for q in np.asarray(qs, float)])

    @property
    def contact_reach(self) -> np.ndarray:
        """R (n,) [m]: no contact point is farther than R_j from joint j's axis, in any posture, so
        no contact point moves faster than sum_j R_j |q'_j| (the wall's conservative advancement,
        :func:`cmp.simulation.execute_batch_stepwise`). R_j is the longest chain of placement
        offsets from joint j to a contact point it moves (rotations keep lengths). With a joint
        that is not revolute (a prismatic one lengthens the chain with its position) R is inf: no
        bound, every physics step checks every point."""
        if self._reach is None:
            m = self.model
            reach = np.zeros(self.n)
            if any(m.joints[j].shortname() not in _REVOLUTE for j in range(1, m.njoints)):
                reach[:] = np.inf
            for f in self.tips:
                length, j = float(np.linalg.norm(m.frames[f].placement.translation)), m.frames[f].parentJoint
                while j > 0:
                    reach[m.joints[j].idx_v] = max(reach[m.joints[j].idx_v], length)
                    length += float(np.linalg.norm(m.jointPlacements[j].translation))
                    j = m.parents[j]
            self._reach = reach
        return self._reach

    def link_tips(self, qs: np.ndarray) -> np.ndarray:
        """The contact points at each of B postures qs (B, n) [m], (B, len(tips), d); the last is
        the end effector."""
        return self.points_along(qs)[:, 1:]

    def tip_jacobians_at(self, tips: np.ndarray, q: np.ndarray) -> np.ndarray:
        """The world-aligned Jacobians (len(tips), d, n) of every contact point at posture q (its
        :meth:`link_tips` ``tips``, which the planar arm's closed form uses instead of q)."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return np.array(self.tip_jacobians())

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """Task Jacobian dy/dq, shape (d, n)."""
        return pin.computeFrameJacobian(self.model, self.data, q, self.ee, _LWA)[: self.d].copy()

    def position_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End-effector position y and task Jacobian J at q from one frame's pass."""
        J = pin.computeFrameJacobian(self.model, self.data, q, self.ee, _LWA)[: self.d].copy()
        return pin.updateFramePlacement(self.model, self.data, self.ee).translation[: self.d].copy(), J

    def task_state(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """End-effector position y, velocity y' = J v and Jacobian J in one kinematic pass."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        J = pin.getFrameJacobian(self.model, self.data, self.ee, _LWA)[: self.d]
        return self.data.oMf[self.ee].translation[: self.d].copy(), J @ v, J.copy()

    def jacobian_time_variation(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """dJ/dt of the task Jacobian at (q, v), shape (d, n)."""
        pin.computeJointJacobiansTimeVariation(self.model, self.data, q, v)
        pin.updateFramePlacements(self.model, self.data)
        return pin.getFrameJacobianTimeVariation(self.model, self.data, self.ee, _LWA)[: self.d].copy()

    def tip_jacobians(self) -> list[np.ndarray]:
        """Jacobians (d, n) of every contact point, valid after ``computeJointJacobians`` and
        ``updateFramePlacements`` on the same q."""
        return [pin.getFrameJacobian(self.model, self.data, f, _LWA)[: self.d] for f in self.tips]

    def task_acceleration(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """End-effector acceleration y'' = J a + J' v [m/s^2], shape (d,)."""
        pin.forwardKinematics(self.model, self.data, q, v, a)
        acc = pin.getFrameClassicalAcceleration(self.model, self.data, self.ee, _LWA)
        return acc.linear[: self.d].copy()

    def check_reach(self, y: np.ndarray) -> None:
        """Raise ParameterError if y is plainly out of reach (the planar arm knows its reach)."""

    def inverse_kinematics(
        self, y: ArrayLike, q_seed: ArrayLike, tol: float = 1e-10, max_iter: int = 200
    ) -> np.ndarray:
        """Joint angles placing the end effector at y, by damped least squares from q_seed."""
        y = np.asarray(y, float)
        if y.shape != (self.d,) or not np.all(np.isfinite(y)):
            raise ParameterError(f"a point of {self.name!r}'s task space is {self.d} finite numbers, got {y.tolist()}")
        self.check_reach(y)
        q = np.array(q_seed, float)
        if q.shape != (self.n,):
            raise ParameterError(f"{self.name!r} has {self.n} joints; the IK seed has {q.size}")
        for _ in range(max_iter):
            err = y - self.forward_kinematics(q)
            if np.linalg.norm(err) < tol:
                return q
            J = self.jacobian(q)
            q = q + J.T @ np.linalg.solve(J @ J.T + 1e-6 * np.eye(self.d), err)
        raise ParameterError(f"inverse kinematics did not converge for {y.tolist()}")

    def posture_at(self, y: ArrayLike, q_seed: ArrayLike) -> np.ndarray:
        """:meth:`inverse_kinematics` of a start y, refused (ParameterError naming the joint) if the
        posture leaves the joint limits."""
        q = self.inverse_kinematics(y, q_seed)
        why = self.limit_violation(q)
        if why is not None:
            raise ParameterError(f"the start {np.round(np.asarray(y, float), 3).tolist()}: {why}")
        return q

    @property
    def has_position_limits(self) -> bool:
        """Whether any joint has a position limit (the planar arm's joints have none)."""
        return bool(np.isfinite(self.position_lower).any() or np.isfinite(self.position_upper).any())

    def limit_violation(self, qs: np.ndarray, margin: float = 0.0) -> str | None:
        """Why joint positions qs (K, n) leave the model's position limits (narrowed by
        ``margin`` [rad] on each side), naming the first joint; None when they stay inside."""
        qs = np.atleast_2d(np.asarray(qs, float))
        lo, hi = self.position_lower + margin, self.position_upper - margin
        bad = (qs < lo) | (qs > hi)
        if not bad.any():
            return None
        j = int(np.flatnonzero(bad.any(axis=0))[0])
        worst = float(qs[:, j].min() if (qs[:, j] < lo[j]).any() else qs[:, j].max())
        return (
            f"joint {self.joint_names[j]} would leave its range [{self.position_lower[j]:.3g}, "
            f"{self.position_upper[j]:.3g}] rad (it needs {worst:.3g})"
        )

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

    def gravity_torques(self, q: np.ndarray) -> np.ndarray:
        """g(q) of the compensation model [N m] (zeros without compensation), shape (n,)."""
        if self.gravity_model is None:
            return np.zeros(self.n)
        return pin.computeGeneralizedGravity(self.gravity_model, self._gravity_data, q).copy()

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


def scaled_model(model: pin.Model, inertia_scale: float, mass_scale: float, payload_kg: float, ee: int) -> pin.Model:
    """A copy of ``model`` with every body's rotational inertia about its CoM x inertia_scale x
    mass_scale, its mass x mass_scale, and a point mass payload_kg at frame ``ee``'s origin."""
    out = model.copy()
    for j in range(1, out.njoints):
        I = out.inertias[j]
        out.inertias[j] = pin.Inertia(I.mass * mass_scale, I.lever, I.inertia * inertia_scale * mass_scale)
    if payload_kg > 0:
        frame = out.frames[ee]
        point = pin.Inertia(payload_kg, frame.placement.translation, np.zeros((3, 3)))
        out.inertias[frame.parentJoint] = out.inertias[frame.parentJoint] + point
    return out
