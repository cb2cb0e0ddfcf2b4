"""The paper's N-link planar arm as a Pinocchio model built in code, and the dynamics
conditions every robot shares (:class:`ArmParams`).

Revolute joints about the world z axis, links along their local x axis, the task space is the
end effector's (x, y) position in the plane. Forward dynamics is Pinocchio's ABA, inverse
dynamics its RNEA; nothing here writes dynamics by hand. The generic part is
:class:`cmp.robot.Robot`; :class:`PlanarArm` adds the closed forms its planar chain allows.

Each :class:`PlanarArm` owns one ``pinocchio.Data``; it must not be shared across threads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from cmp.errors import ParameterError
from cmp.params import bounded, check_bounds
from cmp.robot import Robot, scaled_model


@dataclass(frozen=True)
class ArmParams:
    """The dynamics conditions of a robot, and the geometry of the planar arm (all links alike).

    ``n_links``, ``link_length``, ``link_mass``, ``com_ratio`` and ``link_inertia`` shape the
    planar arm only; a URDF robot (:mod:`cmp.robots`) has its own. The rest applies to every
    robot. The two scales are the paper's "inertia parameter" and a harder variant: ``inertia_scale``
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
    gravity: bool = False  # planar: gravity -g * y_hat in the plane of motion (a vertical arm); 3-D: -g * z_hat
    g: float = bounded(9.81, 0.0, 100.0, "m/s^2", "gravitational acceleration")
    payload_kg: float = bounded(0.0, 0.0, 100.0, "kg", "a point mass at the end effector", slider=(0.0, 5.0))
    # the controller adds g(q) of the model it knows (the arm before any change), as torque-controlled
    # arms do in their own controller; only with gravity on
    gravity_compensation: bool = False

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
    if params.payload_kg > 0:
        model = scaled_model(model, 1.0, 1.0, params.payload_kg, model.getFrameId("ee"))
    return model


class PlanarArm(Robot):
    """The paper's planar arm (:class:`cmp.robot.Robot`), with closed forms of its own.

    Shapes: q, v, a, tau (n,); task positions y (2,); task Jacobian J (2, n).
    """

    def __init__(self, params: ArmParams | None = None, gravity_model: pin.Model | None = None):
        self.params = params or ArmParams()
        model = build_model(self.params)
        if gravity_model is None and self.params.gravity and self.params.gravity_compensation:
            gravity_model = model.copy()  # the controller knows the arm as it is now
        self._support = np.tri(self.params.n_links, dtype=bool)  # [i, j]: joint j moves the tip of link i
        super().__init__(
            model,
            "ee",
            2,
            "planar3" if self.params.n_links == 3 else f"planar{self.params.n_links}",
            gravity_model=gravity_model,
            kinematics_key=(self.params.n_links, self.params.link_length),
        )

    def _contact_frames(self) -> list[int]:
        return [self.model.getFrameId(f"tip{i + 1}") for i in range(self.params.n_links)]

    def with_params(self, **changes) -> PlanarArm:
        """A new arm (own model and data) with some parameters changed; a compensating controller
        keeps the model it knew (a change of dynamics is what the TP has to learn)."""
        params = replace(self.params, **changes)
        keep = self.gravity_model if params.gravity and params.gravity_compensation else None
        return PlanarArm(params, gravity_model=keep)

    # --- kinematics: closed forms -----------------------------------------------------------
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

    def tip_jacobians_at(self, tips: np.ndarray, q: np.ndarray | None = None) -> np.ndarray:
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

    def check_reach(self, y: np.ndarray) -> None:
        if np.linalg.norm(y) > self.params.reach * (1 - 1e-6):
            raise ParameterError(f"point {y.tolist()} is out of reach ({self.params.reach} m)")
