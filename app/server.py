"""Starting the lab from the command line: uvicorn (REST + landing page) and viser together.

The viser server is started by the FastAPI lifespan (see :mod:`app.main`), so one process, two
ports. Ctrl-C makes uvicorn leave the lifespan: the viewer and engine threads are joined and
both ports released.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
from pathlib import Path

from app.origins import split_host
from app.settings import TOKEN_ENV, Settings
from cmp.errors import ParameterError
from cmp.params import bounds_of
from cmp.robots import ROBOTS


def add_arguments(parser: argparse.ArgumentParser) -> None:
    s = Settings
    parser.add_argument("--host", default=s.host, help=f"address to bind (default {s.host})")
    parser.add_argument("--port", type=int, default=s.port, help=f"REST API port (default {s.port})")
    parser.add_argument("--viewer-port", type=int, default=s.viewer_port, help=f"viser port (default {s.viewer_port})")
    parser.add_argument("--no-viewer", action="store_true", help="REST only, for automation")
    parser.add_argument("--pace", choices=("live", "fast"), default=s.pace, help=f"initial pace (default {s.pace})")
    speed = bounds_of(Settings, "speed")
    parser.add_argument(
        "--speed",
        type=float,
        default=Settings.speed,
        help=f"live pace: real time x speed, in {speed.describe()} (default {Settings.speed:g})",
    )
    parser.add_argument(
        "--database",
        type=Path,
        default=None,
        help="the CMP database, an SQLite file of learned CMPs, the library and what Generalise predicts from "
        "(default $XDG_DATA_HOME/cmp-lab/cmps.sqlite)",
    )
    parser.add_argument(
        "--library",
        type=Path,
        default=None,
        help="folder of CMPs saved as JSON by older labs, imported into the database once "
        "(default $XDG_DATA_HOME/cmp-lab/library)",
    )
    parser.add_argument(
        "--state-file",
        type=Path,
        default=None,
        help="SQLite database (e.g. lab.sqlite) that keeps the lab's state (config, targets, CMPs, history) "
        "across restarts, saved after every iteration; a JSON state file of an older lab is imported",
    )
    # Saves follow every iteration now: the old interval is accepted, and ignored, so command lines still work.
    parser.add_argument("--state-interval", type=float, default=None, help=argparse.SUPPRESS)
    details = bounds_of(Settings, "history_details")
    parser.add_argument(
        "--history-details",
        type=int,
        default=Settings.history_details,
        help=f"iterations whose per-target errors the history keeps, in {details.describe()} "
        f"(older: summaries; default {Settings.history_details})",
    )
    parser.add_argument(
        "--token", default=None, help=f"write token when --host is not loopback (default ${TOKEN_ENV} or generated)"
    )
    parser.add_argument(
        "--allowed-host",
        action="append",
        default=[],
        type=host_name,
        metavar="NAME[:PORT]",
        help="one more name this lab answers to and whose pages may change it (repeatable; "
        "default: localhost, 127.0.0.1, [::1] and --host only; see README, Access)",
    )
    parser.add_argument(
        "--engine-nice",
        type=int,
        default=Settings.engine_nice,
        choices=range(20),
        metavar="0-19",
        help=f"Linux: lower the learning thread's CPU priority by this much, so that requests and the viewer "
        f"come first on a busy machine (default {Settings.engine_nice}; 0: same priority)",
    )
    parser.add_argument(
        "--robot",
        default=s.robot,
        metavar="NAME|PATH.urdf",
        help=f"the robot the lab starts on: {', '.join(ROBOTS)} (the 3-D ones need cmp-lab[robots]) or a URDF "
        f"file with --ee-frame (default {s.robot})",
    )
    parser.add_argument("--ee-frame", default=None, metavar="NAME", help="the end-effector frame of a --robot URDF")
    parser.add_argument(
        "--package-dir", default=None, metavar="DIR", help="where a --robot URDF's package:// paths resolve"
    )


def host_name(value: str) -> str:
    try:
        split_host(value)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return value


def port_free(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def run(args: argparse.Namespace) -> int:
    try:
        settings = settings_of(args)
        check_robot(settings)
        check_database(settings)
    except ParameterError as exc:
        print(f"cmp-lab: {exc}", file=sys.stderr)
        return 2
    if not port_free(args.host, args.port):
        print(f"cmp-lab: port {args.port} on {args.host} is in use; pass --port")
        return 1
    # timeout_keep_alive: an idle or slow client's connection is dropped after 5 s; h11 caps header
    # sizes and the app's BodyLimit caps bodies, so no request can hold more than its own thread.
    import uvicorn  # here, not at the top: `cmp-lab reproduce` builds this parser without the web stack

    from app.main import create_app

    uvicorn.run(create_app(settings), host=args.host, port=args.port, log_level="warning", timeout_keep_alive=5)
    return 0


def settings_of(args: argparse.Namespace) -> Settings:
    """The lab's settings from the command line (ParameterError names a value out of its range)."""
    return Settings(
        host=args.host,
        port=args.port,
        viewer=not args.no_viewer,
        viewer_port=args.viewer_port,
        pace=args.pace,
        speed=args.speed,
        library=args.library,
        database=args.database,
        state_file=args.state_file,
        history_details=args.history_details,
        token=args.token,
        engine_nice=args.engine_nice,
        allowed_hosts=tuple(args.allowed_host),
        robot=args.robot,
        ee_frame=args.ee_frame,
        package_dir=args.package_dir,
        announce=True,
    )


def check_robot(settings: Settings) -> None:
    """Load the lab's robot and its preset once, before anything starts: ParameterError (one
    line: unknown name, a URDF missing, unparsable or without the frame) otherwise. The URDF
    parser's own report on stderr is held back: the one line says it."""
    from app.engine.robots import load

    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            load("paper", settings.n_targets, settings.robot_params())
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def check_database(settings: Settings) -> None:
    """Open the CMP database once before anything starts: ParameterError (one line) for a file that
    is not SQLite or was written by a newer lab, which is left as it is."""
    from app.store.database import DatabaseError
    from app.store.lab_database import LabDatabase, default_path

    try:
        LabDatabase(settings.database or default_path()).close()
    except DatabaseError as exc:
        raise ParameterError(f"--database: {exc}") from None
