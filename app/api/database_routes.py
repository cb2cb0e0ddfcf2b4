"""REST routes of the CMP database: store what the lab learned, list rows, predict a CMP.

Plain ``def`` routes: the file is read and written here, on the request's thread
(:class:`app.store.lab_database.LabDatabase` holds one lock around it); the engine only exports
copies of its CMPs, so a slow disk never stalls learning. A prediction reads the model fitted to
the lab's task, fitting it first when the task's rows changed.
"""

from __future__ import annotations

import math

from fastapi import APIRouter, HTTPException, Path, Query, Request

from app.api.database_schemas import AddLearnedOut, DatabaseList, GeneraliseIn, GeneraliseOut, RowOut, Skipped
from app.api.database_schemas import Uncertainty as UncertaintyOut
from app.api.schema_types import ERROR_RESPONSES
from app.engine import commands as c
from app.engine.cmp_io import export_cmp
from app.engine.engine import Engine
from app.store.cmp_database import Row
from app.store.lab_database import LabDatabase

router = APIRouter(prefix="/api", tags=["database"], responses=ERROR_RESPONSES)
_NUMBER = r"[-+]?(\d{1,15}(\.\d{0,15})?|\.\d{1,15})([eE][-+]?\d{1,2})?"  # finite, as float() reads it
BOX = rf"^{_NUMBER}(,{_NUMBER}){{3}}((,{_NUMBER}){{2}})?$"  # 4 or 6 numbers
CENTER = rf"^{_NUMBER},{_NUMBER}(,{_NUMBER})?$"  # 2 or 3 numbers
RowId = Path(..., ge=1, le=2**63 - 1, description="a row's id (GET /api/database lists them)")


def database(request: Request) -> LabDatabase:
    return request.app.state.database


def _engine(request: Request) -> Engine:
    return request.app.state.engine


def row_out(r: Row) -> RowOut:
    t = r.task
    return RowOut(
        id=r.id,
        name=r.name,
        robot=t.robot,
        target=list(t.target),
        start=list(t.start),
        period_s=t.period_s,
        payload_kg=t.payload_kg,
        inertia_scale=t.inertia_scale,
        mass_scale=t.mass_scale,
        gravity=t.gravity,
        gravity_compensation=t.gravity_compensation,
        gains={k: float(v) for k, v in vars(t.gains).items()},
        iterations=r.iterations,
        final_rms_error_m=r.final_rms_error_m,
        learning_gain=r.learning_gain,
        lead_s=r.lead_s,
        saved_at=r.saved_at,
    )


def _numbers(text: str | None, what: str, counts: tuple[int, ...]) -> list[float] | None:
    """A query parameter of comma-separated finite numbers, as many as one of ``counts``."""
    if text is None:
        return None
    try:
        xs = [float(x) for x in text.split(",")]
    except ValueError:
        xs = []
    if len(xs) not in counts or not all(math.isfinite(x) for x in xs):
        raise HTTPException(
            422, f"{what} must be {' or '.join(map(str, counts))} comma-separated finite numbers, got {text!r}"
        )
    return xs


@router.post("/database/add-learned")
def add_learned(request: Request) -> AddLearnedOut:
    """Store every target's learned CMP with its task (robot, target, start, period, gains, dynamics
    conditions) and how it was learned, in one transaction; returns the rows added. Targets that have
    not learned on their present path are left out (``skipped``); 409 when none has."""
    export = _engine(request).call(c.ExportLearned())
    rows, skipped = database(request).add_learned(export)
    if not rows:
        why = "; ".join(f"target {j}: {reason}" for j, reason in skipped)
        raise HTTPException(409, f"nothing learned to store yet ({why}): start learning first")
    return AddLearnedOut(
        iteration=export.iteration,
        added=[row_out(r) for r in rows],
        skipped=[Skipped(target=j, reason=why) for j, why in skipped],
    )


@router.get("/database")
def list_rows(
    request: Request,
    robot: str | None = Query(None, max_length=1000, description="only this robot's rows"),
    box: str | None = Query(
        None, pattern=BOX, description="targets inside the box 'x0,y0,x1,y1' (or 'x0,y0,z0,x1,y1,z1') [m]"
    ),
    center: str | None = Query(None, pattern=CENTER, description="with radius: targets near 'x,y' or 'x,y,z' [m]"),
    radius: float | None = Query(None, ge=0, le=1e3, allow_inf_nan=False, description="with center [m]"),
) -> DatabaseList:
    """Rows (without their CMPs) by id, filtered by robot and by a region of their target: a box, or
    a radius around a center."""
    b = _numbers(box, "box", (4, 6))
    cen = _numbers(center, "center", (2, 3))
    if (cen is None) != (radius is None):
        raise HTTPException(422, "center and radius go together")
    corners = None if b is None else (b[: len(b) // 2], b[len(b) // 2 :])
    db = database(request)
    rows, count = db.read(lambda d: (d.rows(robot, corners, cen, radius), d.count()))
    return DatabaseList(database=str(db.path), count=count, rows=[row_out(r) for r in rows])


@router.get("/database/rows/{row_id}")
def export_row(request: Request, row_id: int = RowId) -> dict:
    """One row's CMP as a file of the JSON library's format (``cmp`` is what ``PUT /api/cmp`` loads)."""
    try:
        return database(request).read(lambda d: d.export_file(row_id))
    except KeyError as exc:
        raise HTTPException(404, str(exc.args[0])) from None


@router.delete("/database/rows/{row_id}")
def delete_row(request: Request, row_id: int = RowId) -> dict:
    """Delete one row (404 if there is none); the models of its task are refitted when next used."""
    try:
        database(request).write(lambda d: d.delete(row_id))
    except KeyError as exc:
        raise HTTPException(404, str(exc.args[0])) from None
    return {"deleted": row_id}


@router.post("/generalise")
def generalise(body: GeneraliseIn, request: Request) -> GeneraliseOut:
    """The CMP predicted for a new target of the lab's task from the stored CMPs (Gaussian process
    regression, :mod:`cmp.generalisation`), with its uncertainty. The lab is not changed (``PUT
    /api/cmp`` loads the CMP; ``PUT /api/targets`` with ``generalise`` adds targets with theirs). A
    target far outside the stored ones, of the wrong length, or too few stored CMPs: 422 with the
    library's message."""
    snap = _engine(request).snapshot()
    predicted = database(request).predict(snap.task, body.target, body.payload_kg)
    p = predicted.prediction
    cmp_json = export_cmp(p.primitive(p.tp_w.shape[1], predicted.params), 0)
    cmp_json["target"] = None
    return GeneraliseOut(
        cmp=cmp_json,
        uncertainty=UncertaintyOut(
            tp_w_std=p.tp_w_std.tolist(),
            tp_w_std_mean_Nm=float(p.tp_w_std.mean()),
            dmp_g_std=p.dmp_g_std.tolist(),
            distance=p.distance,
            method=p.method,
            nearest_row=predicted.nearest_row,
            rows=predicted.rows,
            refit=predicted.refit,
        ),
    )
