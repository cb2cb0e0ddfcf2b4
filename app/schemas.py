"""Pydantic models of the REST API: request bodies are validated here, then turned into commands.

Ranges match the library's own checks so that most invalid input is a 422 before it reaches the
engine; whatever the library still rejects becomes a 422 too (see :mod:`app.api`). Units are SI.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from app import wall_experiment

Point = tuple[float, float]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class GainsPatch(Strict):
    kp: float | None = Field(None, ge=0, le=1e7, description="task stiffness [N/m], Eq. (8)")
    kd: float | None = Field(None, ge=0, le=1e7, description="task damping [N s/m], Eq. (8)")
    ki: float | None = Field(None, ge=0, le=1e7, description="acceleration gain [N s^2/m], Eq. (8)")
    kn: float | None = Field(None, ge=0, le=1e7, description="null-space damping [N m s/rad], Eq. (8)")
    alpha_t: float | None = Field(None, ge=0, le=1e4, description="TP learning gain on position, Eq. (10)")
    beta_t: float | None = Field(None, ge=0, le=1e4, description="TP learning gain on velocity, Eq. (10)")
    n_kernels: int | None = Field(None, ge=2, le=500, description="kernels per TP, Eq. (9); resets the TPs")


class RobotPatch(Strict):
    inertia_scale: float | None = Field(None, ge=1e-3, le=1e3, description="rotational inertia factor [-]")
    mass_scale: float | None = Field(None, ge=1e-3, le=1e3, description="mass factor [-]")
    gravity: bool | None = Field(None, description="gravity in the plane of motion (vertical arm)")


class WallPatch(Strict):
    enabled: bool | None = None
    point: Point | None = Field(None, description="a point of the wall [m]")
    normal: Point | None = Field(None, description="normal towards the free side [-], normalised")
    stiffness: float | None = Field(None, gt=0, le=1e7, description="[N/m]")
    damping: float | None = Field(None, ge=0, le=1e5, description="[N s/m]")


class ConfigPatch(Strict):
    gains: GainsPatch | None = None
    robot: RobotPatch | None = None
    wall: WallPatch | None = None
    pace: Literal["live", "fast"] | None = None
    speed: float | None = Field(None, ge=0.05, le=100, description="live pace: real time x speed")


class TargetsPut(Strict):
    targets: list[Point] = Field(..., min_length=1, max_length=64, description="target positions [m]")
    active_target: int = Field(0, ge=0, description="the target shown in detail (TP plots, demonstrations)")


class ResetBody(Strict):
    scope: Literal["tp", "all"] = Field("all", description="'tp': zero the TPs; 'all': back to the preset")


class PresetBody(Strict):
    name: str


class DemonstrationIn(Strict):
    dt: float = Field(..., gt=0, le=1.0, description="sample step of the positions [s]")
    positions: list[Point] = Field(..., min_length=4, max_length=20000, description="end-effector path [m]")


class DemonstrationOut(BaseModel):
    fit_error_m: float
    target: Point


class WallExperimentIn(Strict):
    target: int | None = Field(None, ge=0, description="target index; default the active one")
    fraction: float = Field(wall_experiment.FRACTION, ge=0.05, le=0.95, description="wall position along the reach [-]")
    stiffness: float = Field(wall_experiment.STIFFNESS, gt=0, le=1e7, description="[N/m]")
    damping: float = Field(wall_experiment.DAMPING, ge=0, le=1e5, description="[N s/m]")


class Accepted(BaseModel):
    status: str
    iteration: int


# --- the CMP as JSON (GET/PUT /api/cmp) ----------------------------------------------------------
class DMPParamsModel(Strict):
    alpha_z: float
    beta_z: float
    passes: int
    n_kernels: int
    h: float
    lam: float
    P0: float
    w0: float


class DMPModel(Strict):
    omega: float = Field(..., description="phase velocity [rad/s]")
    g: list[float]
    w: list[list[float]]
    y0: list[float]
    z0: list[float]
    params: DMPParamsModel


class TPParamsModel(Strict):
    alpha_t: float
    beta_t: float
    lead: float
    n_kernels: int
    h: float
    lam: float
    P0: float
    w0: float


class TPModel(Strict):
    w: list[list[float]] = Field(..., description="weights [N m], (n_kernels, n_joints)")
    P: list[float] = Field(..., description="covariances, (n_kernels,)")
    params: TPParamsModel


class GainsModel(Strict):
    kp: float
    kd: float
    ki: float
    kn: float


class SimModel(Strict):
    dt: float
    substeps: int


class CMPModel(Strict):
    target: int | None = Field(None, ge=0, description="target the CMP belongs to; default the active one")
    dmp: DMPModel
    tp: TPModel
    gains: GainsModel
    sim: SimModel | None = None
