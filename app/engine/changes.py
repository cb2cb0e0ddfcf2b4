"""Typed partial changes of the lab's configuration: what a :class:`~app.engine.commands.Configure` carries.

Each change names the fields of one library dataclass that a user may set; a field left None
keeps its value. :meth:`apply` makes the new dataclass with :func:`dataclasses.replace`, so
the library's own ``__post_init__`` checks it against the ranges declared in :mod:`cmp.params`
(the one place where they are written). The gains of Eq. (8) and the TP's learning rates of
Eq. (10) are apart: ``alpha_t``, ``beta_t`` and the number of kernels belong to the TP.

    Configure(gains=GainsChange(kp=150.0), tp=TPChange(alpha_t=10.0))
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from cmp.contact import Wall
from cmp.controller import Gains
from cmp.errors import ParameterError
from cmp.experiments import LAWS
from cmp.kernels import VonMisesBasis
from cmp.params import Bounds, bounds_of
from cmp.robots import ConditionedRobot, RobotParams
from cmp.torque_primitive import TPParams

LAW_START: dict[str, tuple[float, float]] = {
    law.tp.learning_error: (law.tp.lead, law.tp.initial_gain) for law in (LAWS["eq10"], LAWS["cmp-lab"])
}
"""Each learning error's first lead [s] and learning gain, as :data:`cmp.experiments.LAWS` start them."""

TP_KERNELS = Bounds(
    2,
    500,
    "",
    "kernels per TP, Eq. (9); resets the TPs",
    integer=True,
    slider=bounds_of(VonMisesBasis, "n").slider,
)
"""The lab's range of kernels per TP: the library's basis allows up to 2000, but every target keeps
its kernels' activations along its period (kernels x samples), so the lab stops at 500."""


@dataclass(frozen=True)
class Change:
    """Base: the fields that are not None are the change."""

    def given(self) -> dict[str, Any]:
        """The changed fields by name."""
        return {f.name: v for f in fields(self) if (v := getattr(self, f.name)) is not None}

    @classmethod
    def of(cls, values: dict[str, Any] | None) -> Any:
        """The change of the fields of ``values`` that this kind of change has (others are not its)."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in (values or {}).items() if k in names})

    def __bool__(self) -> bool:
        return bool(self.given())

    def _floats(self, *names: str) -> None:
        for name in names:
            v = getattr(self, name)
            if v is not None and not isinstance(v, bool):
                object.__setattr__(self, name, float(v))


@dataclass(frozen=True)
class GainsChange(Change):
    """Feedback gains of Eq. (8), :class:`cmp.controller.Gains`."""

    kp: float | None = None
    kd: float | None = None
    ki: float | None = None
    kn: float | None = None
    kq: float | None = None

    def __post_init__(self) -> None:
        self._floats("kp", "kd", "ki", "kn", "kq")

    def apply(self, gains: Gains) -> Gains:
        return replace(gains, **self.given())


@dataclass(frozen=True)
class TPChange(Change):
    """The TP's learning error and gain, Eq. (10)'s rates and its number of kernels (Eq. 9),
    :class:`TPParams`. A change of the learning error brings that error's own first lead and
    gain (:data:`LAW_START`) unless the change names the gain."""

    learning_error: str | None = None
    initial_gain: float | None = None
    alpha_t: float | None = None
    beta_t: float | None = None
    n_kernels: int | None = None

    def __post_init__(self) -> None:
        self._floats("initial_gain", "alpha_t", "beta_t")
        if self.n_kernels is not None and not TP_KERNELS.contains(self.n_kernels):
            raise ParameterError(f"n_kernels must be an integer in {TP_KERNELS.describe()}, got {self.n_kernels!r}")
        if self.learning_error is not None and self.learning_error not in LAW_START:
            raise ParameterError(f"learning_error must be one of {sorted(LAW_START)}, got {self.learning_error!r}")

    def apply(self, tp: TPParams) -> TPParams:
        rates = {k: v for k, v in self.given().items() if k != "n_kernels"}
        if self.learning_error is not None and self.learning_error != tp.learning_error:
            lead, gain = LAW_START[self.learning_error]
            rates = {"lead": lead, "initial_gain": gain, **rates}
        new = replace(tp, **rates)
        if self.n_kernels is not None and self.n_kernels != tp.basis.n:
            new = replace(new, basis=VonMisesBasis(self.n_kernels))
        return new


ROBOT_FIELDS = ("model", "ee_frame", "package_dir")  # RobotChange's fields that name the robot itself


@dataclass(frozen=True)
class RobotChange(Change):
    """Which robot (:class:`cmp.robots.RobotParams`: ``model``, ``ee_frame``, ``package_dir``) and
    its dynamics conditions (:class:`cmp.arm.ArmParams`: scales, payload, gravity and its
    compensation). A new model is a new robot: its preset loads (:meth:`app.engine.lab.Lab.configure`)."""

    model: str | None = None  # a name of cmp.robots.ROBOTS or a path to a .urdf file
    ee_frame: str | None = None  # the end-effector frame (a URDF's is needed)
    package_dir: str | None = None  # where a URDF's package:// paths resolve
    inertia_scale: float | None = None
    mass_scale: float | None = None
    payload_kg: float | None = None  # [kg] at the hand
    gravity: bool | None = None
    gravity_compensation: bool | None = None

    def __post_init__(self) -> None:
        self._floats("inertia_scale", "mass_scale", "payload_kg")

    def robot_params(self, current: RobotParams, current_ee: str) -> RobotParams | None:
        """The robot this change switches to, or None if it names none other than ``current``,
        whose end-effector frame is ``current_ee`` (a field left None is the current one's);
        ParameterError for an unknown name or a URDF without its frame."""
        if self.model is None:
            return None
        new = RobotParams(self.model, self.ee_frame, self.package_dir)
        same = (
            new.model == current.model
            and new.ee_frame in (None, current_ee)
            and new.package_dir in (None, current.package_dir)
        )
        return None if same else new

    def conditions(self) -> RobotChange:
        """This change without the fields that name the robot: its dynamics conditions alone."""
        return replace(self, model=None, ee_frame=None, package_dir=None)

    def apply(self, arm: ConditionedRobot) -> ConditionedRobot:
        given = {k: v for k, v in self.given().items() if k not in ROBOT_FIELDS}
        return arm.with_params(**given) if given else arm


@dataclass(frozen=True)
class WallChange(Change):
    """The wall, :class:`cmp.contact.Wall`, and whether executions meet it."""

    enabled: bool | None = None
    point: tuple[float, ...] | None = None  # [m], 2 or 3 numbers: the robot's task dimension
    normal: tuple[float, ...] | None = None  # [-], towards the free side
    stiffness: float | None = None  # [N/m]
    damping: float | None = None  # [N s/m]

    def __post_init__(self) -> None:
        self._floats("stiffness", "damping")
        for name in ("point", "normal"):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, tuple(float(x) for x in v))

    def apply(self, wall: Wall) -> Wall:
        return replace(wall, **{k: v for k, v in self.given().items() if k != "enabled"})
