"""The lab described as the fields of a :class:`~app.engine.snapshot.Snapshot` (the engine adds
status, pace and version): what a Setup and a Lab publish, as frozen values."""

from __future__ import annotations

from types import MappingProxyType
from typing import TYPE_CHECKING

from app.engine.snapshot import GainsState, RobotState, TPState, WallState, frozen

if TYPE_CHECKING:
    from app.engine.lab import Lab
    from app.engine.setup import Setup


def gains_state(s: Setup) -> GainsState:
    g = s.gains
    return GainsState(g.kp, g.kd, g.ki, g.kn, g.kq)


def tp_state(s: Setup) -> TPState:
    t = s.tp_params
    return TPState(t.learning_error, t.initial_gain, t.alpha_t, t.beta_t, t.basis.n)


def robot_state(s: Setup) -> RobotState:
    return s.robot_state()


def wall_state(s: Setup) -> WallState:
    w = s.wall
    return WallState(s.wall_enabled, w.point, w.normal, w.stiffness, w.damping)


def snapshot_parts(lab: Lab) -> dict:
    """The snapshot fields the lab knows."""
    s, j = lab.setup, lab.setup.active
    history = lab.history.view()  # O(details window), not O(iterations)
    return dict(
        iteration=lab.iteration,
        targets=tuple(s.targets),
        active_target=j,
        gains=gains_state(s),
        tp=tp_state(s),
        robot=robot_state(s),
        wall=wall_state(s),
        last_rms_error_m=history.last.mean_rms_error_m if history.last else None,
        preset=s.preset,
        y0=tuple(map(float, s.scenario.y0)),
        reach=s.reach,
        history=history,
        desired=tuple(c.reference.y for c in s.cmps),
        previous_paths=tuple(lab.previous[j]),
        rest_points=frozen(s.arm.points(s.q0(j))),
        torques=lab.torques,
        demonstration=s.demonstration,
        archive=MappingProxyType(dict(lab.archive)),
        restored_iteration=lab.restored_iteration,
        resets=lab.generation - 1,
        events=tuple(lab.events),
        drawing=s.arm.drawing,
        rest_q=frozen(s.q0(j)),
        generalise=lab.generalise,
        generalised=tuple(lab.generalised),
        task=s.task(),
    )
