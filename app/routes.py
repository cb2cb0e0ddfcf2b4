"""The REST routes: read snapshots, or turn a validated body into an engine command and wait for it.

Reads are ``async`` and never wait for the engine: the state and history bodies are JSON bytes
the engine made once when it published the snapshot (one locked reference read per request).
Writes are plain ``def`` routes, run on FastAPI's thread pool, which block until the engine has
applied the command, then answer with the state that includes it.
"""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Query, Request, Response

from app import commands as c
from app import serialize
from app.cmp_io import build_cmp
from app.engine import Engine
from app.schema_types import ERROR_RESPONSES
from app.schemas import (
    Accepted,
    CMPModel,
    ConfigPatch,
    DemonstrationIn,
    DemonstrationOut,
    PresetBody,
    ResetBody,
    TargetsPut,
    WallExperimentIn,
)
from app.wall_experiment import run_wall_experiment

router = APIRouter(prefix="/api", responses=ERROR_RESPONSES)


def engine(request: Request) -> Engine:
    return request.app.state.engine


def state_response(request: Request) -> Response:
    """The latest state, as serialized by the engine at publication."""
    return Response(engine(request).bodies().state, media_type="application/json")


def accepted(request: Request) -> Accepted:
    s = engine(request).snapshot()
    return Accepted(status=s.status, iteration=s.iteration)


@router.get("/health")
async def health(request: Request) -> dict:
    """``{"status": "ok"}`` while the engine thread runs."""
    return {"status": "ok" if engine(request).alive else "engine stopped"}


@router.get("/state")
async def get_state(request: Request) -> Response:
    """Status, iteration, pace, targets, gains, robot, wall, last error [m] and error message."""
    return state_response(request)


@router.patch("/config")
def patch_config(body: ConfigPatch, request: Request) -> Response:
    """Change any subset of gains, robot, wall, pace and speed; returns the new state."""
    dump = body.model_dump(exclude_none=True)
    engine(request).call(
        c.Configure(
            gains=c.freeze(dump.get("gains")),
            robot=c.freeze(dump.get("robot")),
            wall=c.freeze(dump.get("wall")),
            pace=body.pace,
            speed=body.speed,
        )
    )
    return state_response(request)


@router.post("/robot/bump-inertia")
def bump_inertia(
    request: Request,
    factor: float = Query(5.0, ge=1e-3, le=1e3, allow_inf_nan=False, description="in [0.001, 1000] [-]"),
) -> Response:
    """Multiply the arm's rotational inertia by ``factor`` (the paper's change of dynamics)."""
    engine(request).call(c.BumpInertia(factor))
    return state_response(request)


@router.put("/targets")
def put_targets(body: TargetsPut, request: Request) -> Response:
    """Replace the targets (each DMP is relearned, the TPs are kept) and choose the active one."""
    if body.active_target >= len(body.targets):
        raise HTTPException(
            422, f"active_target {body.active_target} must be < the number of targets ({len(body.targets)})"
        )
    engine(request).call(c.SetTargets(tuple(body.targets), body.active_target))
    return state_response(request)


@router.post("/learning/start")
def start(request: Request) -> Accepted:
    """Learn continuously in the current pace."""
    engine(request).call(c.Start())
    return accepted(request)


@router.post("/learning/pause")
def pause(request: Request) -> Accepted:
    engine(request).call(c.Pause())
    return accepted(request)


@router.post("/learning/step")
def step(request: Request, wait: bool = True) -> Accepted:
    """One iteration (every target once), then pause; with ``wait`` the reply comes when it is done."""
    reply = engine(request).submit(c.Step())
    if wait:
        reply.result(engine(request).settings.command_timeout)
    return accepted(request)


@router.post("/learning/reset")
def reset(request: Request, body: ResetBody | None = None) -> Accepted:
    """``scope="tp"`` zeroes the TPs and history; ``"all"`` (default) reloads the preset."""
    engine(request).call(c.Reset((body or ResetBody()).scope))
    return accepted(request)


@router.post("/presets")
def preset(body: PresetBody, request: Request) -> Response:
    """Load a named preset (``paper``, ``four-targets``, ``vertical-gravity``, ``slow``)."""
    engine(request).call(c.ApplyPreset(body.name))
    return state_response(request)


@router.get("/history")
async def get_history(
    request: Request, since: int = Query(0, ge=0, le=10**9, description="skip the first ``since`` iterations")
) -> Response:
    """Mean and per-target RMS and max errors [m] of every iteration (after ``since``)."""
    return Response(engine(request).bodies().history(since), media_type="application/json")


@router.get("/iterations/{n}")
async def get_iteration(n: int, request: Request) -> dict:
    """t, y_d, y, q, tau, tau_f and contact force of every target's execution in iteration n."""
    s = engine(request).snapshot()
    ex = s.executions(n)
    if ex is None and 0 < n <= s.restored_iteration:
        raise HTTPException(
            404,
            f"iteration {n} ran before the lab restarted from its state file (at iteration "
            f"{s.restored_iteration}); the state file keeps the history (GET /api/history), not the time series",
        )
    if ex is None:
        raise HTTPException(
            404,
            f"iteration {n} is not stored (completed: {s.iteration}; the last "
            f"{engine(request).settings.max_stored_iterations} are kept)",
        )
    return serialize.iteration(n, ex)


@router.post("/demonstrations")
def demonstration(body: DemonstrationIn, request: Request) -> DemonstrationOut:
    """Learn the active target's DMP from a demonstrated path (closed into one period)."""
    err = engine(request).call(c.LearnDemonstration(body.dt, tuple(body.positions)))
    s = engine(request).snapshot()
    return DemonstrationOut(fit_error_m=err, target=s.targets[s.active_target])


@router.get("/cmp")
def get_cmp(request: Request, target: int | None = Query(None, ge=0, le=63)) -> dict:
    """The CMP of one target (default the active one): DMP and TP weights and all parameters."""
    return engine(request).call(c.ExportCMP(target))


@router.put("/cmp")
def put_cmp(body: CMPModel, request: Request) -> Response:
    """Load a CMP (as returned by GET) into its target, validated by the library; another
    ``format_version``, missing keys or wrong shapes are a 422 that says which."""
    loaded = build_cmp(body.model_dump())
    engine(request).call(c.LoadCMP(body.target, loaded))
    return state_response(request)


@router.post("/experiments/wall")
def wall_experiment(request: Request, body: WallExperimentIn | None = None) -> dict:
    """The collision test now (CMP vs high gain): impulses [N s] and force time series [N]."""
    body = body or WallExperimentIn()
    setup = engine(request).call(c.PrepareWallExperiment(body.target))
    return run_wall_experiment(setup, body.fraction, body.stiffness, body.damping)
