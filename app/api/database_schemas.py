"""Pydantic models of the database routes (:mod:`app.api.database_routes`)."""

from __future__ import annotations

from pydantic import BaseModel, Field

from app.api.schema_types import Finite, Point, Strict, param
from cmp.arm import ArmParams


class RowOut(BaseModel):
    """One stored CMP without its JSON (``GET /api/database/rows/{id}`` gives that): its task and how it was learned."""

    id: int
    name: str | None = Field(..., description="a library entry's name (not generalised from); null: a learned CMP")
    robot: str
    target: list[float] = Field(..., description="[m], 2 or 3 numbers")
    start: list[float] = Field(..., description="[m], the DMP's y0")
    period_s: float
    payload_kg: float
    inertia_scale: float
    mass_scale: float
    gravity: bool | None = Field(..., description="null: not recorded (a row of an older lab or an import)")
    gravity_compensation: bool | None
    gains: dict[str, float] = Field(..., description="Eq. (8)'s gains it was learned with")
    iterations: int | None = Field(..., description="iterations learned on its path; null: not known")
    final_rms_error_m: float | None = Field(..., description="RMS error of its last execution [m]")
    learning_gain: float | None
    lead_s: float | None
    saved_at: float = Field(..., description="[s] since the epoch")


class DatabaseList(BaseModel):
    database: str = Field(..., description="the SQLite file")
    count: int = Field(..., description="rows in the file, whatever the filters")
    rows: list[RowOut]


class Skipped(BaseModel):
    target: int
    reason: str


class AddLearnedOut(BaseModel):
    iteration: int = Field(..., description="the lab's completed iterations when the CMPs were taken")
    added: list[RowOut]
    skipped: list[Skipped] = Field(..., description="targets not stored, and why")


class GeneraliseIn(Strict):
    target: Point = Field(..., description="[m], robot.task_dim numbers: where the new reach goes")
    payload_kg: Finite | None = param(ArmParams, "payload_kg", description="payload of the query; default the lab's")


class Uncertainty(BaseModel):
    tp_w_std: list[list[float]] = Field(..., description="predictive std of each TP weight [N m], (n_kernels, joints)")
    tp_w_std_mean_Nm: float = Field(..., description="their mean [N m]")
    dmp_g_std: list[float] = Field(..., description="predictive std of the DMP's anchor g [m]")
    distance: float = Field(..., description="from the nearest stored target, in the stored targets' spread [-]")
    method: str = Field(
        ..., description="gp (Gaussian process) or lwr (locally weighted regression); +model: about the robot's model"
    )
    nearest_row: int = Field(..., description="database id of the nearest stored CMP")
    rows: int = Field(..., description="stored CMPs the model is fitted to")
    refit: bool = Field(..., description="the model was fitted for this request (the task's rows had changed)")


class GeneraliseOut(BaseModel):
    cmp: dict = Field(
        ...,
        description="the predicted CMP, as GET /api/cmp gives one (target null: PUT loads it into the active target)",
    )
    uncertainty: Uncertainty
