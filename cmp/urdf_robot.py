"""A robot from a URDF file: Pinocchio's model of it, some joints locked, its dynamics scaled.

``pinocchio.buildModelFromUrdf`` reads the kinematics, inertias and limits; joints that play no
part in reaching (the Panda's fingers) are locked at a position with
``pinocchio.buildReducedModel``. The task space is the end-effector frame's 3-D position.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin

from cmp.arm import ArmParams
from cmp.errors import ParameterError
from cmp.robot import Drawing, Robot, frame_id, scaled_model


def load_urdf(path: str | Path, locked: Mapping[str, float] | None = None) -> pin.Model:
    """Pinocchio's model of the URDF at ``path`` with the ``locked`` joints fixed at their
    positions; a clear ParameterError for a file that is missing or does not parse."""
    path = Path(path)
    if not path.is_file():
        raise ParameterError(f"URDF file {str(path)!r} does not exist")
    try:
        model = pin.buildModelFromUrdf(str(path))
    except (RuntimeError, ValueError) as error:
        first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise ParameterError(f"URDF file {str(path)!r} does not parse: {first}") from None
    if not locked:
        return model
    missing = [name for name in locked if not model.existJointName(name)]
    if missing:
        raise ParameterError(f"{path.name}: no joint named {missing[0]!r} to lock")
    q_ref = pin.neutral(model)
    for name, value in locked.items():
        q_ref[model.joints[model.getJointId(name)].idx_q] = value
    return pin.buildReducedModel(model, [model.getJointId(name) for name in locked], q_ref)


class UrdfRobot(Robot):
    """A 3-D arm from a URDF (:func:`load_urdf`) under the dynamics conditions of ``params``
    (the scales, the payload, gravity and its compensation; the planar fields play no part).

    ``nominal`` is the model as the URDF gives it; the plant is it scaled by ``params``. A
    compensating controller adds g(q) of the model it was first made with, so that a change of
    dynamics (:meth:`with_params`) is for the TP to learn, as on a real arm.
    """

    def __init__(
        self,
        nominal: pin.Model,
        ee_frame: str,
        name: str,
        params: ArmParams | None = None,
        drawing: Drawing | None = None,
        gravity_model: pin.Model | None = None,
        key: tuple | None = None,
    ):
        self.params = params or ArmParams(gravity=True, gravity_compensation=True)
        if not nominal.existFrame(ee_frame):
            frames = [f.name for f in nominal.frames if f.type == pin.FrameType.BODY][-4:]
            raise ParameterError(
                f"end-effector frame {ee_frame!r} is not in the model {name!r} (its last bodies: {', '.join(frames)})"
            )
        self.nominal = nominal
        p = self.params
        plant = scaled_model(nominal, p.inertia_scale, p.mass_scale, p.payload_kg, frame_id(nominal, ee_frame))
        plant.gravity = pin.Motion(np.array([0.0, 0.0, -p.g if p.gravity else 0.0]), np.zeros(3))
        if gravity_model is None and p.gravity and p.gravity_compensation:
            gravity_model = plant.copy()
        super().__init__(
            plant,
            ee_frame,
            3,
            name,
            gravity_model=gravity_model if p.gravity and p.gravity_compensation else None,
            drawing=drawing,
            kinematics_key=key or (name, ee_frame, nominal.nq),
        )

    def with_params(self, **changes) -> UrdfRobot:
        """A new robot (own model and data) with some of ``params`` changed; a compensating
        controller keeps the model it knew."""
        return UrdfRobot(
            self.nominal,
            self.ee_frame,
            self.name,
            replace(self.params, **changes),
            self.drawing,
            self.gravity_model,
            self.kinematics_key,
        )
