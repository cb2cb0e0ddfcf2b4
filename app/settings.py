"""Settings of one lab instance: where it listens, how the engine paces itself, who may change it.

A frozen dataclass so that tests can build an app with fast settings
(``Settings(realtime=False, viewer=False, n_targets=2)``) and the command line with real ones.
The write token (:func:`resolve_token`) is decided here because both the REST API
(:mod:`app.api.access`) and the viewer (:mod:`app.viewer.access`) enforce it.
"""

from __future__ import annotations

import ipaddress
import os
import secrets
from dataclasses import dataclass
from pathlib import Path

from cmp.params import bounded, check_bounds
from cmp.robots import RobotParams

TOKEN_ENV = "CMP_LAB_TOKEN"  # the write token when --token is not given


@dataclass(frozen=True)
class Settings:
    """Everything :func:`app.main.create_app` needs to know."""

    host: str = "127.0.0.1"  # bind address of both servers (viser's own default is 0.0.0.0)
    port: int = 8000  # REST API and landing page
    viewer: bool = True  # start the viser viewer
    viewer_port: int = 8080  # [-], 0 picks a free port
    viewer_rate: float = 30.0  # [Hz], scene updates in the viewer's render loop
    realtime: bool = True  # live pace waits for executions to play at real time x speed
    n_targets: int = bounded(
        8, 1, 64, "", "targets of the preloaded reaching scenario (and most a lab has)", integer=True
    )
    pace: str = "live"  # initial pace: "live" or "fast"
    speed: float = bounded(4.0, 0.05, 100.0, "", "live pace: executions play at real time x this", slider=(0.25, 16.0))
    max_stored_iterations: int = 200  # [-], iterations whose time series stay available
    history_details: int = bounded(
        1000, 1, 100_000, "", "iterations whose per-target errors the history keeps (older: summaries)", integer=True
    )
    announce: bool = False  # print the URLs once both servers listen (the command line does)
    switch_interval: float = 0.0005  # [s], GIL switch interval while the app runs (see app.main)
    engine_nice: int = bounded(10, 0, 19, "", "Linux: how much lower the engine thread's CPU priority is", integer=True)
    command_timeout: float = 30.0  # [s], how long a route waits for the engine to apply a command
    library: Path | None = None  # JSON CMPs of older labs, imported once; None: $XDG_DATA_HOME/cmp-lab/library
    database: Path | None = None  # the CMP database (SQLite); None: $XDG_DATA_HOME/cmp-lab/cmps.sqlite
    state_file: Path | None = None  # SQLite database where the lab's state survives restarts; None: not kept
    token: str | None = None  # write token beyond localhost; None: $CMP_LAB_TOKEN or generated
    max_body_bytes: int = bounded(2 << 20, 1 << 10, 1 << 30, "B", "larger request bodies are a 413", integer=True)
    allowed_hosts: tuple[str, ...] = ()  # more names of this lab ("name" or "name:port"; app.origins checks them)
    robot: str = "planar3"  # the robot the lab starts on: a name of cmp.robots.ROBOTS or a .urdf path
    ee_frame: str | None = None  # its end-effector frame (a URDF's is needed)
    package_dir: str | None = None  # where a URDF's package:// paths resolve

    def __post_init__(self) -> None:
        if self.pace not in ("live", "fast"):
            raise ValueError(f"pace must be 'live' or 'fast', got {self.pace!r}")
        check_bounds(self)

    def robot_params(self) -> RobotParams:
        """The robot the lab starts on (ParameterError: unknown name, a URDF without its frame)."""
        return RobotParams(self.robot, self.ee_frame, self.package_dir)


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and ``localhost``; False for 0.0.0.0 and any other address."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def resolve_token(host: str, token: str | None) -> str | None:
    """The write token: None on loopback (no token needed), else --token, the env var or a new one."""
    if is_loopback(host):
        return None
    return token or os.environ.get(TOKEN_ENV) or secrets.token_urlsafe(24)
