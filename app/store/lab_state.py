"""The lab's state on disk (``--state-file PATH``): what is saved, and how it goes back into a lab.

What is saved is what a user set up and what the arm learned: the preset, gains, robot, wall,
pace, speed, the targets and the active one, each target's CMP (as ``GET /api/cmp`` returns it),
and the learning progress (:mod:`app.engine.progress`): the iteration count, the history
(every iteration's summary, the recent ones' per-target errors and divergence marks) and each
target's learning state (the adapted gain and lead, and the last errors of Eq. 10). After a
restart ``GET /api/state`` shows the same iteration, ``GET /api/history`` the same entries, and
learning continues at iteration N + 1 with the update the stopped lab would have made.

The file is an SQLite database (:mod:`app.store.state_db`), written by
:class:`app.store.keeper.StateKeeper` after every iteration and every change. This module holds
what both that file and the older JSON files (format versions 1 and 2, :func:`read_json`, which a
lab imports once) need: :func:`capture` asks the engine for the CMPs and the progress in one
command (one instant) and reads the config from the snapshot; :func:`restore` checks everything
first, then queues the commands that rebuild the lab, so this module never touches the lab itself.

The stored time series (``GET /api/iterations/{n}``) are not saved: 200 iterations of 8 targets
are some 9 million numbers, for data that only explains the past. After a restart
``GET /api/iterations/{n}`` for an iteration from before it is a 404 that says so.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from app.engine import commands as c
from app.engine import progress, serialize
from app.engine.changes import GainsChange, RobotChange, TPChange, WallChange
from app.engine.cmp_io import LoadedCMP, build_cmp
from app.engine.engine import Engine
from app.engine.snapshot import Snapshot
from cmp.errors import CMPError
from cmp.robots import PLANAR, RobotParams

FORMAT = "cmp-lab/state"  # of the JSON files
READABLE_VERSIONS = (1, 2)  # of the JSON files: 2 with iteration, history and learning states; 1 config and CMPs


class StateFileError(CMPError, ValueError):
    """A state file that this lab cannot read."""


def config_of(s: Snapshot) -> dict[str, Any]:
    """The config a state file keeps, as ``GET /api/state`` says it."""
    return {
        "preset": s.preset,
        "pace": s.pace,
        "speed": s.speed,
        "targets": [list(t) for t in s.targets],
        "active_target": s.active_target,
        "gains": {**asdict(s.gains), **asdict(s.tp)},  # as GET /api/state says them
        "robot": serialize.robot(s.robot),
        "wall": {**asdict(s.wall), "point": list(s.wall.point), "normal": list(s.wall.normal)},
        "generalise": bool(s.generalise),
    }


def robot_switch(saved: dict[str, Any]) -> RobotChange:
    """The change to the robot a saved config names; a config without one (saved before the
    lab ran on other robots) names the planar arm, which it was saved on."""
    if not isinstance(saved, dict):
        raise TypeError(f"robot must be an object, got {type(saved).__name__}")
    model, ee_frame, package_dir = saved.get("model", PLANAR), saved.get("ee_frame"), saved.get("package_dir")
    RobotParams(model, ee_frame, package_dir)  # an unknown name: refused before the lab is touched
    return RobotChange(model=model, ee_frame=ee_frame, package_dir=package_dir)


def capture(engine: Engine) -> tuple[dict[str, Any], progress.Progress]:
    """Everything to save: the JSON-able config and CMPs, and the progress; the CMPs and the
    progress come from one engine command (one instant)."""
    cmps, prog = engine.call(c.ExportState())
    s = engine.snapshot()  # published with (or after) the command: the config of that instant or later
    return {**config_of(s), "cmps": cmps}, prog


def read_json(path: Path) -> dict[str, Any]:
    """A JSON state file of format version 1 or 2 (before the SQLite file); StateFileError when unreadable."""
    try:
        body = json.loads(Path(path).read_bytes())
    except (ValueError, UnicodeDecodeError) as exc:
        raise StateFileError(f"state file {path} is not valid JSON: {exc}") from None
    if not isinstance(body, dict) or body.get("format") != FORMAT:
        raise StateFileError(f"{path} is not a CMP Lab state file")
    version = body.get("format_version")
    if isinstance(version, bool) or version not in READABLE_VERSIONS:
        readable = " and ".join(map(str, READABLE_VERSIONS))
        raise StateFileError(f"{path} has format version {version!r}; this lab reads versions {readable}")
    return body


@dataclass(frozen=True)
class Plan:
    """A state file read into validated values, before anything is sent to the lab."""

    preset: str
    robot: c.Configure  # the switch to the saved robot (a state from before the robots: the planar arm)
    targets: tuple[tuple[float, ...], ...]
    active_target: int
    configure: c.Configure
    cmps: tuple[LoadedCMP, ...]
    progress: progress.Progress | None  # None in a version-1 file
    generalise: bool = False  # the Generalise switch (a state saved before it: off)


def plan(state: dict[str, Any], prog: progress.Progress | None = None) -> Plan:
    """Check the whole state (CMPs by the library's constructors, the progress ``prog`` or, in a
    version-2 JSON file, by :func:`app.engine.progress.from_json`); StateFileError says what is wrong."""
    try:
        targets = tuple(tuple(float(x) for x in t) for t in state["targets"])
        robot = c.Configure(robot=robot_switch(state["robot"]))
        configure = c.Configure(
            gains=GainsChange.of(state["gains"]),
            tp=TPChange.of(state["gains"]),
            robot=RobotChange.of(state["robot"]),
            wall=WallChange.of(state["wall"]),
            pace=state["pace"],
            speed=float(state["speed"]),
        )
        cmps = tuple(build_cmp(j) for j in state["cmps"])
        if len(cmps) != len(targets):
            raise ValueError(f"{len(cmps)} CMPs for {len(targets)} targets")
        if prog is not None:
            progress.check_progress(prog, len(targets))
        elif state.get("format_version", 1) >= 2:
            prog = progress.from_json(state, len(targets))
        generalise = state.get("generalise", False)
        if not isinstance(generalise, bool):
            raise TypeError(f"generalise must be true or false, got {generalise!r}")
        active = int(state["active_target"])
        return Plan(str(state["preset"]), robot, targets, active, configure, cmps, prog, generalise)
    except (KeyError, TypeError, ValueError) as exc:
        raise StateFileError(f"the state file does not describe a lab: {type(exc).__name__}: {exc}") from exc


def restore(engine: Engine, state: dict[str, Any], prog: progress.Progress | None = None) -> None:
    """Rebuild the saved lab through commands (each validated as if it came over REST).

    A file refused by :func:`plan` leaves the lab untouched. What only the lab can check (a
    target out of this arm's reach, errors of another length than the period) is refused
    part-way; the lab is then put back to the preset, pace and speed it had (as at start).
    """
    p = plan(state, prog)
    before = engine.snapshot()
    try:
        engine.call(p.robot)  # first: the preset, targets and CMPs that follow are the robot's
        engine.call(c.ApplyPreset(p.preset))
        engine.call(c.SetTargets(p.targets, p.active_target))
        engine.call(p.configure)
        for j, loaded in enumerate(p.cmps):
            engine.call(c.LoadCMP(j, loaded))
        engine.call(c.SetTargets(None, p.active_target))  # LoadCMP moved each target to its DMP
        if p.progress is not None:
            engine.call(c.RestoreProgress(p.progress))  # the commands above reset the history
        if p.generalise:  # last: the targets and CMPs above are the saved ones, not predictions
            engine.call(c.Configure(generalise=True))
    except (TypeError, ValueError, CMPError) as exc:
        r = before.robot
        engine.call(c.Configure(robot=RobotChange(model=r.model, ee_frame=r.ee_frame, package_dir=r.package_dir)))
        engine.call(c.ApplyPreset(before.preset))
        engine.call(c.Configure(pace=before.pace, speed=before.speed))
        raise StateFileError(f"the state file does not fit this lab: {type(exc).__name__}: {exc}") from exc
