"""The FastAPI application: ``create_app(settings)``, its lifespan and its error handling.

The lifespan starts the engine thread and the viser viewer and stops both (threads joined,
ports released). Invalid input is a 422 with a ``message`` that says what is wrong, whether
pydantic or the library found it.
"""

from __future__ import annotations

import gc
import re
import sys
from concurrent.futures import TimeoutError as FutureTimeout
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import FileResponse, JSONResponse
from fastapi_offline import FastAPIOffline
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.api.access import BodyLimit, TokenGuard, cors_origins
from app.api.database_routes import router as database_router
from app.api.library_routes import router as library_router
from app.api.page_headers import PageHeaders
from app.api.routes import router
from app.api.schemas import STIFFNESS_RULE
from app.api.site_guard import WRITE_HEADER, SiteGuard
from app.api.timing import ServerTiming
from app.engine.engine import Engine
from app.engine.errors import Conflict, EngineFault, EngineStopped, NoSuchTarget
from app.origins import Sites
from app.settings import Settings, resolve_token
from app.store import lab_state
from app.store.keeper import StateKeeper
from app.store.lab_database import LabDatabase, default_path
from app.store.library import Library
from cmp.errors import CMPError

STATIC = Path(__file__).resolve().parent.parent / "static"


def _validation_message(exc: RequestValidationError, reach: float | None = None) -> str:
    parts = []
    far = set()  # targets whose coordinates are beyond the bound: said once each, as out of reach
    for e in exc.errors():
        loc = e.get("loc", ())
        if reach is not None and loc[:2] == ("body", "targets") and len(loc) == 4 and "equal" in str(e.get("msg")):
            far.add(loc[2])
            continue
        if e.get("type") == "json_invalid":  # pydantic's "0: JSON decode error" says neither what nor where
            at = e.get("loc", ("body", 0))[-1]
            reason = (e.get("ctx") or {}).get("error", "invalid JSON")
            parts.append(f"the body is not valid JSON ({reason} at character {at}); send a JSON object")
            continue
        where = ".".join(str(x) for x in loc if x != "body")
        msg = e.get("msg")
        if loc and loc[-1] == "stiffness" and e.get("type") == "less_than_equal":
            msg = f"{msg}: {STIFFNESS_RULE}"
        parts.append(f"{where or 'body'}: {msg}")
    for i in sorted(far):
        p = exc.body["targets"][i] if isinstance(exc.body, dict) else "?"
        parts.insert(0, f"target {i} {p} is out of the arm's reach ({reach} m from the base)")
    return "; ".join(parts)


def allowed_methods(app: FastAPI, path: str) -> str:
    """The methods the OpenAPI document lists for this path (Starlette's 405 names only those
    of the first route that matched, and none of a route included from a router)."""
    methods: set[str] = set()
    for template, operations in app.openapi().get("paths", {}).items():
        if re.fullmatch(re.sub(r"\\\{[^}]+\\\}", "[^/]+", re.escape(template)), path):
            methods |= {m.upper() for m in operations}
    if "GET" in methods:
        methods.add("HEAD")
    return ", ".join(sorted(methods))


def create_app(settings: Settings | None = None) -> FastAPI:
    """The lab's app; tests pass fast settings (no real-time pacing, viewer off or on port 0)."""
    settings = settings or Settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        # The engine thread runs long pure-Python loops; a shorter GIL switch interval (default
        # 5 ms) lets request threads in sooner, which keeps REST latency low while learning.
        previous_interval = sys.getswitchinterval()
        sys.setswitchinterval(min(previous_interval, settings.switch_interval))
        database = app.state.database = open_database(settings)
        engine = Engine(settings, predictor=database)
        engine.start()
        viewer = keeper = None
        app.state.engine, app.state.viewer, app.state.keeper = engine, None, None
        try:
            if settings.state_file is not None:
                keeper = app.state.keeper = start_keeper(engine, settings)
            if settings.viewer:
                from app.viewer.viewer import Viewer

                viewer = Viewer(engine, settings, app.state.token, database)
                viewer.start()
                app.state.viewer = viewer
            if settings.announce:
                announce(settings, viewer.port if viewer else None, app.state.token)
            # What startup created (modules, the scene) lives until shutdown: keep it out of the
            # cyclic collector's full passes, which otherwise pause every thread for ~50 ms.
            gc.freeze()
            yield
        finally:
            if viewer is not None:
                viewer.stop()
            if keeper is not None:
                keeper.stop()  # detaches (one last save, while the engine still runs) and closes the file
            engine.stop()
            database.close()
            sys.setswitchinterval(previous_interval)

    # FastAPIOffline (package fastapi-offline) serves Swagger UI and ReDoc from its own files, not a CDN:
    # /docs and /redoc work on a machine without internet.
    app = FastAPIOffline(
        title="CMP Lab",
        version="0.1.0",
        lifespan=lifespan,
        description="Compliant Movement Primitives: a learning arm you can steer. SI units throughout.",
    )
    app.state.settings = settings
    app.state.library = Library(settings.library)
    app.state.token = resolve_token(settings.host, settings.token)
    app.include_router(router)
    app.include_router(library_router)
    app.include_router(database_router)
    # Outermost last: the site guard, CORS answers preflights, then the token guard, the body limit.
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)
    if app.state.token is not None:
        app.add_middleware(TokenGuard, token=app.state.token)
    app.add_middleware(
        CORSMiddleware,
        allow_origins=cors_origins(settings.host, settings.port, settings.viewer_port if settings.viewer else None),
        allow_methods=["GET", "PUT", "POST", "PATCH", "DELETE"],
        allow_headers=["content-type", "authorization", "x-cmp-lab-token", WRITE_HEADER.lower()],
        expose_headers=["server-timing"],
    )
    sites = Sites.of(settings.host, settings.allowed_hosts)

    def viewer_port() -> int | None:
        return app.state.viewer.port if getattr(app.state, "viewer", None) else None

    # Outside CORS: a foreign Host, a write from a foreign page or one a page could forge is a 403.
    app.add_middleware(SiteGuard, sites=sites, port=settings.port, viewer_port=viewer_port)
    app.add_middleware(ServerTiming)  # times everything the lab does for a request
    # Outermost: only the lab's own pages may frame a response (refusals and errors included).
    app.add_middleware(PageHeaders, sites=sites, port=settings.port, viewer_port=viewer_port)

    @app.exception_handler(RequestValidationError)
    async def invalid_body(request: Request, exc: RequestValidationError):
        reach = request.app.state.engine.snapshot().reach
        return JSONResponse(
            status_code=422, content={"message": _validation_message(exc, reach), "detail": jsonable_errors(exc)}
        )

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException):
        headers = dict(getattr(exc, "headers", None) or {})
        message = str(exc.detail)
        if exc.status_code == 405:
            headers["Allow"] = allowed_methods(request.app, request.url.path)
            message = f"method {request.method} is not allowed here; allowed: {headers['Allow']}"
        return JSONResponse(
            status_code=exc.status_code, content={"message": message, "detail": exc.detail}, headers=headers or None
        )

    @app.exception_handler(CMPError)
    @app.exception_handler(ValueError)
    async def invalid_value(request: Request, exc: Exception):
        status = 404 if isinstance(exc, NoSuchTarget) else 409 if isinstance(exc, Conflict) else 422
        msg = plain(str(exc))
        return JSONResponse(status_code=status, content={"message": msg, "detail": msg})

    @app.exception_handler(EngineFault)
    async def fault(request: Request, exc: Exception):
        msg = f"the engine failed: {exc}; POST /api/learning/reset recovers"
        return JSONResponse(status_code=503, content={"message": msg, "detail": msg})

    @app.exception_handler(EngineStopped)
    async def stopped(request: Request, exc: Exception):
        return JSONResponse(status_code=503, content={"message": str(exc), "detail": str(exc)})

    @app.exception_handler(FutureTimeout)
    async def timeout(request: Request, exc: Exception):
        msg = f"the engine did not answer within {settings.command_timeout} s"
        return JSONResponse(status_code=504, content={"message": msg, "detail": msg})

    @app.get("/api/info", tags=["lab"])
    async def info(request: Request) -> dict:
        """Where the viewer is (port, or null when it is off) and the API docs."""
        viewer = request.app.state.viewer
        return {"viewer_port": viewer.port if viewer else None, "docs": "/docs", "openapi": "/openapi.json"}

    @app.get("/", include_in_schema=False)
    async def landing():
        return FileResponse(STATIC / "index.html")

    return app


def open_database(settings: Settings) -> LabDatabase:
    """The lab's CMP database (``--database``), with the JSON library folder of older labs imported
    into it as named rows the first time this database meets that folder (reported on stderr)."""
    database = LabDatabase(settings.database or default_path())
    folder = Library(settings.library).folder
    try:
        ids = database.write(lambda db: db.import_library_once(folder, settings.robot))
    except (CMPError, ValueError, OSError, KeyError) as exc:  # a file it cannot read: said, retried next start
        print(f"cmp-lab: the CMP library {folder} was not imported into {database.path}: {exc}", file=sys.stderr)
        return database
    if ids:
        print(f"cmp-lab: imported {len(ids)} CMPs of the library {folder} into {database.path}", file=sys.stderr)
    return database


def start_keeper(engine: Engine, settings: Settings) -> StateKeeper:
    """Restore the state file (a JSON one of an older lab is imported; an unreadable one is moved
    aside and reported) and save after every iteration and change."""
    assert settings.state_file is not None
    keeper = StateKeeper(engine, settings.state_file)
    try:
        keeper.load()
    except lab_state.StateFileError as exc:
        aside = keeper.move_aside()
        print(f"cmp-lab: {exc}; moved it to {aside} and started afresh", file=sys.stderr, flush=True)
    if keeper.imported is not None:
        print(
            f"cmp-lab: imported the JSON state file (kept as {keeper.imported}); "
            f"the lab now saves to the SQLite database {settings.state_file}",
            file=sys.stderr,
            flush=True,
        )
    keeper.start()
    return keeper


def announce(settings: Settings, viewer_port: int | None, token: str | None = None) -> None:
    """The start banner: details first, the lab's own URL last, framed, where the eye lands."""
    host = "localhost" if settings.host in ("127.0.0.1", "0.0.0.0") else settings.host
    lines = []
    if viewer_port is not None:
        lines.append(f"  viewer only    http://{host}:{viewer_port}/")
    lines += [f"  REST API docs  http://{host}:{settings.port}/docs"]
    if token is not None:
        lines.append(f"  write token    {token}   (send 'Authorization: Bearer <token>' with changes)")
        if viewer_port is not None:
            lines.append("  viewer         each tab unlocks its controls with this token (Access folder)")
    lines.append("  Ctrl-C to stop.")
    lab = f"CMP Lab  ->  open http://{host}:{settings.port}/"
    frame = "+" + "-" * (len(lab) + 4) + "+"
    print("\n" + "\n".join(lines) + f"\n\n  {frame}\n  |  {lab}  |\n  {frame}\n", flush=True)


def plain(message: str) -> str:
    """A message with numpy's reprs of scalars (``np.float64(0.5)``) written as plain numbers."""
    return re.sub(r"np\.(?:float|int|uint|bool_?)\d*\(([^()]*)\)", r"\1", message)


def jsonable_errors(exc: RequestValidationError) -> list[dict]:
    return [{"loc": list(e.get("loc", ())), "msg": e.get("msg"), "type": e.get("type")} for e in exc.errors()]
