"""Pydantic models of the REST API: request bodies are validated here, then turned into commands.

Ranges match the library's own checks so that most invalid input is a 422 before it reaches the
engine; whatever the library still rejects becomes a 422 too (see :mod:`app.main`). Units are SI.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, Field
from pydantic import Strict as StrictType

from app.api.schema_types import MAX_ARRAY, MAX_KERNELS, Count, Finite, Point, Strict
from app.engine import wall_experiment
from app.engine.checkpoint import MAX_WEIGHT
from app.engine.presets import PRESETS
from app.engine.workspace import max_wall_stiffness
from cmp.arm import ArmParams
from cmp.simulation import SimParams
from cmp.torque_primitive import TPParams

MAX_DEMO = MAX_ARRAY  # [-], points of one demonstration
StrictBool = Annotated[bool, StrictType()]  # true or false, not 0 or "yes"
MAX_STIFFNESS = max_wall_stiffness(ArmParams(), SimParams())  # [N/m], for the default arm at the lab's step
STIFFNESS_RULE = (
    f"[N/m], at most {MAX_STIFFNESS:.4g} for the default arm: the stiffest wall the physics step h integrates "
    "stably, 2 m / h^2 with m the contact mass of the last link (half of the limit 4 m / h^2); a lighter arm "
    "(mass or inertia scaled down) allows less, and a stiffer wall is then a 409"
)
TPWeight = Annotated[float, StrictType(), Field(allow_inf_nan=False, ge=-MAX_WEIGHT, le=MAX_WEIGHT)]
DMPWeight = Annotated[float, StrictType(), Field(allow_inf_nan=False, ge=-1e6, le=1e6)]


class GainsPatch(Strict):
    kp: Finite | None = Field(None, ge=0, le=1e7, description="task stiffness [N/m], Eq. (8)")
    kd: Finite | None = Field(None, ge=0, le=1e7, description="task damping [N s/m], Eq. (8)")
    ki: Finite | None = Field(None, ge=0, le=1e7, description="acceleration gain [N s^2/m], Eq. (8)")
    kn: Finite | None = Field(None, ge=0, le=1e7, description="null-space damping [N m s/rad], Eq. (8)")
    alpha_t: Finite | None = Field(None, ge=0, le=1e4, description="TP learning gain on position, Eq. (10)")
    beta_t: Finite | None = Field(None, ge=0, le=1e4, description="TP learning gain on velocity, Eq. (10)")
    n_kernels: Count | None = Field(None, ge=2, le=500, description="kernels per TP, Eq. (9); resets the TPs")


class RobotPatch(Strict):
    inertia_scale: Finite | None = Field(None, ge=1e-3, le=1e3, description="rotational inertia factor [-]")
    mass_scale: Finite | None = Field(None, ge=1e-3, le=1e3, description="mass factor [-]")
    gravity: StrictBool | None = Field(None, description="gravity in the plane of motion (vertical arm)")


class WallPatch(Strict):
    enabled: StrictBool | None = None
    point: Point | None = Field(None, description="a point of the wall [m]")
    normal: Point | None = Field(None, description="normal towards the free side [-], normalised")
    stiffness: Finite | None = Field(None, gt=0, le=MAX_STIFFNESS, description=STIFFNESS_RULE)
    damping: Finite | None = Field(None, ge=0, le=1e5, description="[N s/m]")


class ConfigPatch(Strict):
    gains: GainsPatch | None = None
    robot: RobotPatch | None = None
    wall: WallPatch | None = None
    pace: Literal["live", "fast"] | None = None
    speed: Finite | None = Field(None, ge=0.05, le=100, description="live pace: real time x speed")


class TargetsPut(Strict):
    targets: list[Point] = Field(..., min_length=1, max_length=64, description="1 to 64 target positions [m], in reach")
    active_target: Count = Field(0, ge=0, le=63, description="the target shown in detail (TP plots, demonstrations)")


class ResetBody(Strict):
    scope: Literal["tp", "all"] = Field("all", description="'tp': zero the TPs; 'all': back to the preset")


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
        description=f"end-effector path [m]: 4 to {MAX_DEMO} points (the cap), each within ±10 m",
    )


class DemonstrationOut(BaseModel):
    fit_error_m: float = Field(..., description="RMS distance of the learned DMP from the closed path [m]")
    target: list[float] = Field(..., min_length=2, max_length=2, description="the active target now [m]")


class WallExperimentIn(Strict):
    target: Count | None = Field(None, ge=0, le=63, description="target index; default the active one")
    fraction: Finite = Field(wall_experiment.FRACTION, ge=0.05, le=0.95, description="wall along the reach [-]")
    stiffness: Finite = Field(wall_experiment.STIFFNESS, gt=0, le=MAX_STIFFNESS, description=STIFFNESS_RULE)
    damping: Finite = Field(wall_experiment.DAMPING, ge=0, le=1e5, description="[N s/m]")


class Accepted(BaseModel):
    status: str
    iteration: int


# --- the CMP as JSON (GET/PUT /api/cmp) ----------------------------------------------------------
class DMPParamsModel(Strict):
    alpha_z: Finite
    beta_z: Finite
    passes: Count = Field(..., ge=1, le=100)
    n_kernels: Count = Field(..., ge=2, le=MAX_KERNELS)
    h: Finite
    lam: Finite
    P0: Finite
    w0: Finite


class DMPModel(Strict):
    omega: Finite = Field(..., gt=0, le=1e3, description="phase velocity [rad/s]")
    g: list[Finite] = Field(..., min_length=1, max_length=8, description="goal [m], (2,)")
    w: list[list[DMPWeight]] = Field(..., min_length=1, max_length=MAX_KERNELS, description="weights, (n_kernels, 2)")
    y0: list[Finite] = Field(..., min_length=1, max_length=8, description="start [m], (2,)")
    z0: list[Finite] = Field(..., min_length=1, max_length=8, description="start velocity state, (2,)")
    params: DMPParamsModel


class TPParamsModel(Strict):
    alpha_t: Finite
    beta_t: Finite
    lead: Finite
    learning_bandwidth: Finite | None = Field(
        TPParams.learning_bandwidth, gt=0, le=1e3, description="Q-filter band [Hz]; null: none (the paper's law)"
    )
    leakage: Finite = Field(TPParams.leakage, ge=0, le=0.1, description="Q-filter leakage per update [-]")
    dc_leakage: Finite = Field(
        TPParams.dc_leakage, ge=0, le=0.1, description="Q-filter extra leakage of the constant torque [-]"
    )
    n_kernels: Count = Field(..., ge=2, le=MAX_KERNELS)
    h: Finite
    lam: Finite
    P0: Finite
    w0: Finite


class TPModel(Strict):
    w: list[list[TPWeight]] = Field(
        ..., min_length=1, max_length=MAX_KERNELS, description="weights [N m], (n_kernels, n_joints), |w| <= 1e5"
    )
    P: list[Finite] = Field(..., min_length=1, max_length=MAX_KERNELS, description="covariances, (n_kernels,)")
    params: TPParamsModel


class GainsModel(Strict):
    kp: Finite = Field(..., ge=0, le=1e7, description="[N/m], Eq. (8)")
    kd: Finite = Field(..., ge=0, le=1e7, description="[N s/m], Eq. (8)")
    ki: Finite = Field(..., ge=0, le=1e7, description="[N s^2/m], Eq. (8)")
    kn: Finite = Field(..., ge=0, le=1e7, description="[N m s/rad], Eq. (8)")


class SimModel(Strict):
    dt: Finite = Field(..., gt=0, le=0.1, description="control step [s]")
    substeps: Count = Field(..., ge=1, le=100, description="physics substeps per control step")


class CMPModel(Strict):
    format_version: Count | None = Field(
        None, description="format of this CMP (GET /api/cmp says it); another one is refused, none means the current"
    )
    target: Count | None = Field(None, ge=0, description="target the CMP belongs to; default the active one")
    dmp: DMPModel
    tp: TPModel
    gains: GainsModel
    sim: SimModel | None = Field(None, description="checked, then ignored: the lab's own simulation step applies")
