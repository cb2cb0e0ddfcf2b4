"""Pydantic models of the REST API: request bodies are validated here, then turned into commands.

Ranges, units and defaults are read from the library's parameter dataclasses (:func:`param`,
:mod:`cmp.params`), so that most invalid input is a 422 before it reaches the engine; whatever
the library still rejects becomes a 422 too (see :mod:`app.main`). Units are SI.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Annotated, Literal

from pydantic import BaseModel, Field, StrictBool
from pydantic import Strict as StrictType

from app.api.schema_types import (
    MAX_ARRAY,
    MAX_KERNELS,
    MAX_TARGETS,
    AnyIndex,
    Count,
    Finite,
    Point,
    Strict,
    TargetIndex,
    param,
    within,
)
from app.engine.changes import TP_KERNELS
from app.engine.checkpoint import MAX_WEIGHT
from app.engine.cmp_io import OLD_ERROR
from app.engine.presets import PRESETS
from app.engine.wall_experiment import WallTest
from app.engine.workspace import max_wall_stiffness
from app.settings import Settings
from cmp.arm import ArmParams
from cmp.contact import Wall
from cmp.controller import Gains
from cmp.kernels import VonMisesBasis
from cmp.params import bounds_of, default_of
from cmp.periodic_dmp import DMPParams
from cmp.simulation import SimParams
from cmp.torque_primitive import BANDWIDTH, TPParams

MAX_DEMO = MAX_ARRAY  # [-], points of one demonstration
MAX_STIFFNESS = max_wall_stiffness(ArmParams(), SimParams())  # [N/m], for the default arm at the lab's step
STIFFNESS_RULE = (
    f"at most {MAX_STIFFNESS:.4g} N/m for the default arm: the stiffest wall the physics step h integrates "
    "stably, 2 m / h^2 with m the contact mass of the last link (half of the limit 4 m / h^2); a lighter arm "
    "(mass or inertia scaled down) allows less, and a stiffer wall is then a 409"
)
_STIFFNESS = bounds_of(Wall, "stiffness")
WALL_STIFFNESS = replace(_STIFFNESS, hi=min(_STIFFNESS.hi, MAX_STIFFNESS), doc=f"contact stiffness, {STIFFNESS_RULE}")
TPWeight = Annotated[float, StrictType(), Field(allow_inf_nan=False, ge=-MAX_WEIGHT, le=MAX_WEIGHT)]
DMPWeight = Annotated[float, StrictType(), Field(allow_inf_nan=False, ge=-1e6, le=1e6)]


class GainsPatch(Strict):
    """Eq. (8)'s gains (:class:`cmp.controller.Gains`) and the TP's learning rates (:class:`TPParams`)."""

    kp: Finite | None = param(Gains, "kp")
    kd: Finite | None = param(Gains, "kd")
    ki: Finite | None = param(Gains, "ki")
    kn: Finite | None = param(Gains, "kn")
    kq: Finite | None = param(Gains, "kq")
    learning_error: Literal["inverse", "eq10"] | None = Field(
        None,
        description="what the TP learns from: the torque each step lacked (inverse, default) or Eq. (10); "
        "a change starts the learning gain and lead anew at the error's own",
    )
    initial_gain: Finite | None = param(TPParams, "initial_gain", description="learning gain, set now; it adapts")
    alpha_t: Finite | None = param(TPParams, "alpha_t", description="Eq. (10)'s learning gain on position")
    beta_t: Finite | None = param(TPParams, "beta_t", description="Eq. (10)'s learning gain on velocity")
    n_kernels: Count | None = within(TP_KERNELS)


class RobotPatch(Strict):
    """Which robot and its dynamics conditions. A new ``model`` switches the robot: learning
    stops and its preset loads (targets, posture, gravity; then the other fields apply)."""

    model: str | None = Field(
        None,
        min_length=1,
        max_length=1000,
        description="a robot of GET /api/robots (planar3, panda, ur5) or a path to a .urdf file; switches the robot",
    )
    ee_frame: str | None = Field(
        None, min_length=1, max_length=200, description="with model: the end-effector frame (a URDF's is needed)"
    )
    package_dir: str | None = Field(
        None, min_length=1, max_length=1000, description="with a URDF model: where its package:// paths resolve"
    )
    inertia_scale: Finite | None = param(ArmParams, "inertia_scale")
    mass_scale: Finite | None = param(ArmParams, "mass_scale")
    payload_kg: Finite | None = param(ArmParams, "payload_kg")
    gravity: StrictBool | None = Field(None, description="gravity (the planar arm: in its plane, a vertical arm)")
    gravity_compensation: StrictBool | None = Field(
        None, description="the controller adds g(q) of the nominal model (RNEA), as torque-controlled arms do"
    )


class RobotOut(BaseModel):
    """A robot the lab can run on."""

    name: str = Field(..., description="the robot's name, for PATCH /api/config robot.model")
    title: str
    joints: int = Field(..., description="joints kept for reaching (the Panda's fingers are locked)")
    task_dim: int = Field(..., description="numbers of a target, a path point, the wall's point and normal")
    available: bool = Field(..., description="whether it loads here (the 3-D robots need example-robot-data)")


class WallPatch(Strict):
    enabled: StrictBool | None = None
    point: Point | None = Field(None, description="a point of the wall [m]")
    normal: Point | None = Field(None, description="normal towards the free side [-], normalised")
    stiffness: Finite | None = within(WALL_STIFFNESS)
    damping: Finite | None = param(Wall, "damping")


class ConfigPatch(Strict):
    gains: GainsPatch | None = None
    robot: RobotPatch | None = None
    wall: WallPatch | None = None
    pace: Literal["live", "fast"] | None = None
    speed: Finite | None = param(Settings, "speed")
    generalise: StrictBool | None = Field(
        None, description="the Generalise switch: a target added or dragged gets its CMP from the CMP database"
    )


class TargetsPut(Strict):
    targets: list[Point] = Field(
        ...,
        min_length=1,
        max_length=MAX_TARGETS,
        description=f"1 to {MAX_TARGETS} target positions [m] of robot.task_dim numbers (2 or 3), in reach",
    )
    active_target: Count = Field(
        0, ge=0, le=MAX_TARGETS - 1, description="the target shown in detail (TP plots, demonstrations)"
    )
    generalise: StrictBool | None = Field(
        None,
        description="new targets (new positions) get their CMPs predicted from the CMP database; one that cannot "
        "be predicted is a 422 and nothing changes (default: the lab's Generalise switch)",
    )


class ResetBody(Strict):
    scope: Literal["tp", "all"] = Field("all", description="'tp': zero the TPs; 'all': back to the preset")
    keep_gains: StrictBool = Field(
        True, description="with 'all': keep the current gains (false: the preset's gains too)"
    )


class PresetBody(Strict):
    name: str = Field(
        ..., json_schema_extra={"enum": list(PRESETS)}, pattern="^(" + "|".join(PRESETS) + ")$",
        description="a preset name (see the state's preset)",
    )  # fmt: skip


class DemonstrationIn(Strict):
    dt: Finite = Field(..., gt=0, le=1.0, description="sample step of the positions [s]")
    positions: list[Point] = Field(
        ...,
        min_length=4,
        max_length=MAX_DEMO,
        description=f"end-effector path [m]: 4 to {MAX_DEMO} points (the cap) of robot.task_dim numbers, each "
        "within ±10 m",
    )


class FeasibilityOut(BaseModel):
    """What was done to the taught path to make it learnable (see app.engine.feasibility)."""

    return_s: float = Field(..., description="return added to close the path [s] (0: it was closed)")
    harmonics: int = Field(
        ..., description="harmonics kept (-6 dB): min(N/2, sqrt(2 h ln 2), Q-filter band x period) of the kernels"
    )
    cutoff_hz: float = Field(..., description="the low-pass cut-off (-6 dB) in the final period [Hz]")
    smoothing_m: float = Field(..., description="RMS distance of the smoothed path from the drawn one [m]")
    slow_factor: float = Field(..., description="how much the period was stretched [-] (1: not slowed)")
    period_s: float = Field(..., description="the final period [s]")
    peak_speed_m_s: float = Field(..., description="peak speed of the smoothed path before slowing [m/s]")
    peak_acceleration_m_s2: float = Field(..., description="its peak acceleration before slowing [m/s^2]")
    max_speed_m_s: float | None = Field(..., description="speed limit under the current gains [m/s]; null: Kp = 0")
    max_acceleration_m_s2: float | None = Field(..., description="acceleration limit [m/s^2]; null: Kp = 0")


class DemonstrationOut(BaseModel):
    fit_error_m: float = Field(..., description="RMS distance of the learned DMP from the feasible path [m]")
    target: list[float] = Field(..., min_length=2, max_length=3, description="the active target now [m]")
    target_index: int = Field(..., description="the target (0-based, as active_target) that learned the path")
    message: str = Field(..., description="what was changed, in one sentence")
    feasibility: FeasibilityOut


class WallExperimentIn(Strict):
    target: TargetIndex | None = Field(None, description="target index; default the active one")
    fraction: Finite = param(WallTest, "fraction", default_of(WallTest, "fraction"))
    stiffness: Finite = within(WALL_STIFFNESS, default_of(WallTest, "stiffness"))
    damping: Finite = param(Wall, "damping", default_of(WallTest, "damping"))


class Accepted(BaseModel):
    status: str
    iteration: int


# --- the CMP as JSON (GET/PUT /api/cmp) ----------------------------------------------------------
class BasisModel(Strict):
    """The kernels (Eq. 3) and the recursive regression (Eqs. 5-7) that a DMP and a TP both have."""

    n_kernels: Count = param(VonMisesBasis, "n", ...)
    h: Finite
    lam: Finite
    P0: Finite
    w0: Finite


class DMPParamsModel(BasisModel):
    alpha_z: Finite
    beta_z: Finite
    passes: Count = param(DMPParams, "passes", ...)


class DMPModel(Strict):
    omega: Finite = Field(..., gt=0, le=1e3, description="phase velocity [rad/s]")
    g: list[Finite] = Field(..., min_length=1, max_length=8, description="goal [m], (2,)")
    w: list[list[DMPWeight]] = Field(..., min_length=1, max_length=MAX_KERNELS, description="weights, (n_kernels, 2)")
    y0: list[Finite] = Field(..., min_length=1, max_length=8, description="start [m], (2,)")
    z0: list[Finite] = Field(..., min_length=1, max_length=8, description="start velocity state, (2,)")
    params: DMPParamsModel


class TPParamsModel(BasisModel):
    learning_error: Literal["inverse", "eq10"] = Field(
        "eq10", description="absent: eq10, the only error before the inverse one (CMPs saved then)"
    )
    initial_gain: Finite = param(TPParams, "initial_gain", OLD_ERROR.initial_gain)
    alpha_t: Finite
    beta_t: Finite
    lead: Finite
    learning_bandwidth: Finite | None = Field(
        default_of(TPParams, "learning_bandwidth"),
        gt=BANDWIDTH.lo,
        le=BANDWIDTH.hi,
        description=f"Q-filter band [{BANDWIDTH.unit}]; null: none (the paper's law)",
    )
    leakage: Finite = param(TPParams, "leakage", default_of(TPParams, "leakage"))
    dc_leakage: Finite = param(TPParams, "dc_leakage", default_of(TPParams, "dc_leakage"))
    adaptive_lead: StrictBool = Field(default_of(TPParams, "adaptive_lead"), description="lead adapted to the arm")
    lead_max: Finite = param(TPParams, "lead_max", default_of(TPParams, "lead_max"))
    learn_null_space: StrictBool = Field(
        default_of(TPParams, "learn_null_space"), description="the TP learns the null-space error too"
    )


class TPModel(Strict):
    w: list[list[TPWeight]] = Field(
        ..., min_length=1, max_length=MAX_KERNELS, description="weights [N m], (n_kernels, n_joints), |w| <= 1e5"
    )
    P: list[Finite] = Field(..., min_length=1, max_length=MAX_KERNELS, description="covariances, (n_kernels,)")
    params: TPParamsModel


class GainsModel(Strict):
    kp: Finite = param(Gains, "kp", ...)
    kd: Finite = param(Gains, "kd", ...)
    ki: Finite = param(Gains, "ki", ...)
    kn: Finite = param(Gains, "kn", ...)
    kq: Finite = param(Gains, "kq", default_of(Gains, "kq"))


class SimModel(Strict):
    dt: Finite = param(SimParams, "dt", ...)
    substeps: Count = param(SimParams, "substeps", ...)


class CMPModel(Strict):
    format_version: Count | None = Field(
        None, description="format of this CMP (GET /api/cmp says it); another one is refused, none means the current"
    )
    target: AnyIndex | None = Field(
        None, description="target the CMP belongs to; default the active one (one the lab lacks: 404)"
    )
    dmp: DMPModel
    tp: TPModel
    gains: GainsModel
    sim: SimModel | None = Field(None, description="checked, then ignored: the lab's own simulation step applies")
