"""Starting the lab from the command line: uvicorn (REST + landing page) and viser together.

The viser server is started by the FastAPI lifespan (see :mod:`app.main`), so one process, two
ports. Ctrl-C makes uvicorn leave the lifespan: the viewer and engine threads are joined and
both ports released.
"""

from __future__ import annotations

import argparse
import socket
from pathlib import Path

import uvicorn

from app.main import create_app
from app.settings import TOKEN_ENV, Settings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8000, help="REST API port (default 8000)")
    parser.add_argument("--viewer-port", type=int, default=8080, help="viser viewer port (default 8080)")
    parser.add_argument("--no-viewer", action="store_true", help="REST only, for automation")
    parser.add_argument("--pace", choices=("live", "fast"), default="live", help="initial pace (default live)")
    parser.add_argument("--speed", type=float, default=4.0, help="live pace: real time x speed (default 4)")
    parser.add_argument(
        "--library", type=Path, default=None, help="folder of saved CMPs (default $XDG_DATA_HOME/cmp-lab/library)"
    )
    parser.add_argument(
        "--state-file", type=Path, default=None, help="keep the lab's state (config, targets, CMPs) across restarts"
    )
    parser.add_argument(
        "--state-interval", type=float, default=5.0, help="[s] between saves of a changed state (default 5)"
    )
    parser.add_argument(
        "--token", default=None, help=f"write token when --host is not loopback (default ${TOKEN_ENV} or generated)"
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


def port_free(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def run(args: argparse.Namespace) -> int:
    if not port_free(args.host, args.port):
        print(f"cmp-lab: port {args.port} on {args.host} is in use; pass --port")
        return 1
    settings = Settings(
        host=args.host,
        port=args.port,
        viewer=not args.no_viewer,
        viewer_port=args.viewer_port,
        pace=args.pace,
        speed=args.speed,
        library=args.library,
        state_file=args.state_file,
        state_interval=args.state_interval,
        token=args.token,
        engine_nice=args.engine_nice,
        announce=True,
    )
    # timeout_keep_alive: an idle or slow client's connection is dropped after 5 s; h11 caps header
    # sizes and the app's BodyLimit caps bodies, so no request can hold more than its own thread.
    uvicorn.run(create_app(settings), host=args.host, port=args.port, log_level="warning", timeout_keep_alive=5)
    return 0
