"""The REST routes: read snapshots, or turn a validated body into an engine command and wait for it.

Reads never wait for the engine: the state and history bodies are JSON bytes the engine made
once when it published the snapshot (one locked reference read per request). Writes await the
engine's reply on the event loop (no thread held; in fast pace the engine applies commands every
few milliseconds), then answer with the state that includes the change. Only routes with work of
their own (a collision test, parsing a whole CMP) are plain ``def`` routes on the thread pool.
"""

from __future__ import annotations

from dataclasses import asdict

from fastapi import APIRouter, HTTPException, Query, Request, Response

from app.api.schema_types import ERROR_RESPONSES, MAX_TARGETS
from app.api.schemas import (
    Accepted,
    CMPModel,
    ConfigPatch,
    DemonstrationIn,
    DemonstrationOut,
    FeasibilityOut,
    PresetBody,
    ResetBody,
    RobotOut,
    TargetsPut,
    WallExperimentIn,
)
from app.engine import commands as c
from app.engine import serialize
from app.engine.changes import GainsChange, RobotChange, TPChange, WallChange
from app.engine.cmp_io import build_cmp
from app.engine.engine import Engine
from app.engine.robots import robot_list
from app.engine.wall_experiment import WallTest, run_wall_experiment
from cmp.arm import ArmParams
from cmp.params import bounds_of, default_of

INERTIA = bounds_of(ArmParams, "inertia_scale")  # a factor beyond the scale's own range never applies
router = APIRouter(prefix="/api", responses=ERROR_RESPONSES)
HISTORY_LIMIT, HISTORY_MAX_LIMIT = 1000, 10_000  # [-], iterations in one page of GET /api/history
JSON = "application/json"


def engine(request: Request) -> Engine:
    return request.app.state.engine


def state_response(request: Request) -> Response:
    """The latest state, as serialized by the engine at publication."""
    return Response(engine(request).bodies().state, media_type=JSON)


def accepted(request: Request) -> Accepted:
    s = engine(request).snapshot()
    return Accepted(status=s.status, iteration=s.iteration)


@router.get("/health")
async def health(request: Request) -> dict:
    """``{"status": "ok"}`` while the engine thread runs; with ``--state-file``, ``state_file`` says
    how many saves were made, how long the last and the longest took [ms] and the last error."""
    out: dict = {"status": "ok" if engine(request).alive else "engine stopped"}
    keeper = getattr(request.app.state, "keeper", None)
    if keeper is not None:
        out["state_file"] = keeper.status()
    return out


@router.get("/state")
async def get_state(request: Request) -> Response:
    """Status, iteration, pace, targets, gains, robot, wall, last error [m] and error message."""
    return state_response(request)


@router.patch("/config")
async def patch_config(body: ConfigPatch, request: Request) -> Response:
    """Change any subset of gains, robot, wall, pace and speed; returns the new state. A new
    ``robot.model`` switches the robot (learning stops, its preset loads, then the rest applies);
    a robot that does not load is a 422 with the library's message, the lab unchanged."""
    dump = body.model_dump(exclude_none=True)
    gains = dump.get("gains")  # the REST body's gains: Eq. (8)'s and the TP's learning rates
    await engine(request).call_async(
        c.Configure(
            gains=GainsChange.of(gains),
            tp=TPChange.of(gains),
            robot=RobotChange.of(dump.get("robot")),
            wall=WallChange.of(dump.get("wall")),
            pace=body.pace,
            speed=body.speed,
            generalise=body.generalise,
        )
    )
    return state_response(request)


@router.get("/robots")
async def get_robots() -> list[RobotOut]:
    """The robots the lab can run on, with their joints and task dimension; ``available`` says
    whether each loads here. Switch with ``PATCH /api/config {"robot": {"model": NAME}}``."""
    return [RobotOut(**asdict(r)) for r in robot_list()]


@router.post("/robot/bump-inertia")
async def bump_inertia(
    request: Request,
    factor: float = Query(
        default_of(c.BumpInertia, "factor"),
        ge=INERTIA.lo,
        le=INERTIA.hi,
        allow_inf_nan=False,
        description=f"in {INERTIA.describe()} [-]",
    ),
) -> Response:
    """Multiply the arm's rotational inertia by ``factor`` (the paper's change of dynamics)."""
    await engine(request).call_async(c.BumpInertia(factor))
    return state_response(request)


@router.put("/targets")
async def put_targets(body: TargetsPut, request: Request) -> Response:
    """Replace the targets (each DMP is relearned, the TPs are kept) and choose the active one; with
    ``generalise`` (or the lab's switch on) new targets get their CMPs predicted from the database."""
    if body.active_target >= len(body.targets):
        raise HTTPException(
            404, f"there is no active_target {body.active_target}: the body has {len(body.targets)} targets"
        )
    targets = tuple(tuple(t) for t in body.targets)
    await engine(request).call_async(c.SetTargets(targets, body.active_target, body.generalise))
    return state_response(request)


@router.post("/learning/start")
async def start(request: Request) -> Accepted:
    """Learn continuously in the current pace."""
    await engine(request).call_async(c.Start())
    return accepted(request)


@router.post("/learning/pause")
async def pause(request: Request) -> Accepted:
    await engine(request).call_async(c.Pause())
    return accepted(request)


@router.post("/learning/step")
async def step(request: Request, wait: bool = True) -> Accepted:
    """One iteration (every target once), then pause; with ``wait`` the reply comes when it is done."""
    if wait:
        await engine(request).call_async(c.Step())
    else:
        engine(request).submit(c.Step())
    return accepted(request)


@router.post("/learning/reset")
async def reset(request: Request, body: ResetBody | None = None) -> Accepted:
    """``scope="tp"`` zeroes the TPs and history; ``"all"`` (default) reloads the preset and keeps
    the current gains unless ``keep_gains`` is false."""
    body = body or ResetBody()
    await engine(request).call_async(c.Reset(body.scope, body.keep_gains))
    return accepted(request)


@router.post("/presets")
async def preset(body: PresetBody, request: Request) -> Response:
    """Load a named preset (``paper``, ``four-targets``, ``vertical-gravity``, ``slow``)."""
    await engine(request).call_async(c.ApplyPreset(body.name))
    return state_response(request)


@router.get("/history")
async def get_history(
    request: Request,
    since: int = Query(0, ge=0, le=10**9, description="skip the first ``since`` iterations"),
    limit: int = Query(HISTORY_LIMIT, ge=1, le=HISTORY_MAX_LIMIT, description="at most this many iterations"),
    max_points: int | None = Query(
        None, ge=1, le=HISTORY_MAX_LIMIT, description="every iteration after ``since`` in at most this many buckets"
    ),
) -> Response:
    """Errors [m] per iteration, in pages: iterations ``since + 1`` to ``since + limit``, each with
    its mean, std and worst RMS error over the targets, its largest error and whether it diverged;
    the last ``details_window`` iterations also list each target's errors (``targets``). ``total``
    counts the iterations, ``next`` is the ``since`` of the next page (null: none). With
    ``max_points`` the whole rest comes downsampled instead: buckets of equal numbers of consecutive
    iterations (``first_iteration``..``last_iteration``) with the mean of their mean and std errors,
    their worst RMS and largest error, and ``diverged_iterations``, the count of divergences."""
    return Response(engine(request).bodies().history(since, limit, max_points), media_type=JSON)


@router.get("/iterations/{n}", response_model=dict)
def get_iteration(n: int, request: Request) -> Response:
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
    return Response(serialize.dumps(serialize.iteration(n, ex)), media_type=JSON)  # on the thread pool: big


@router.post("/demonstrations")
async def demonstration(body: DemonstrationIn, request: Request) -> DemonstrationOut:
    """Learn the active target's DMP from a demonstrated path, closed into one period, smoothed
    and slowed where the arm could not follow it; the reply says what was changed."""
    taught = await engine(request).call_async(c.LearnDemonstration(body.dt, tuple(tuple(p) for p in body.positions)))
    s = engine(request).snapshot()
    f, lim = taught.feasibility, taught.feasibility.limits
    return DemonstrationOut(
        fit_error_m=taught.fit_error_m,
        target=list(s.targets[taught.target]),
        target_index=taught.target,
        message=f.message(),
        feasibility=FeasibilityOut(
            return_s=f.return_s,
            harmonics=f.harmonics,
            cutoff_hz=f.cutoff_hz,
            smoothing_m=f.smoothing_m,
            slow_factor=f.slow_factor,
            period_s=f.period_s,
            peak_speed_m_s=f.v_peak,
            peak_acceleration_m_s2=f.a_peak,
            max_speed_m_s=None if lim is None else lim.v_max,
            max_acceleration_m_s2=None if lim is None else lim.a_max,
        ),
    )


@router.post("/demonstrations/undo")
async def undo_demonstration(request: Request) -> Response:
    """Put back the DMP (and target) of the target the last demonstration replaced; TP weights
    are kept. 422 when there is nothing to undo. Returns the new state."""
    await engine(request).call_async(c.UndoDemonstration())
    return state_response(request)


@router.get("/cmp", response_model=dict)
async def get_cmp(request: Request, target: int | None = Query(None, ge=0, le=MAX_TARGETS - 1)) -> Response:
    """The CMP of one target (default the active one): DMP and TP weights and all parameters."""
    return Response(serialize.dumps(await engine(request).call_async(c.ExportCMP(target))), media_type=JSON)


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
    return run_wall_experiment(setup, WallTest(body.fraction, body.stiffness, body.damping))
