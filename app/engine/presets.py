"""Named starting points of the lab: the paper's scenario and a few variations.

A preset is a :class:`cmp.experiments.ReachingScenario` plus the lab's own defaults (the wall's
place when it is dropped). ``paper`` is what the lab opens with. The presets are written for the
paper's planar arm; on another robot (:mod:`cmp.robots`) each is the paper's task on that robot
(:meth:`ReachingScenario.on`: its start, circle, plane, posture and gravity) with the preset's
count of targets, period and angle, and its circle scaled as the preset scales the paper's.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from cmp.arm import ArmParams
from cmp.contact import Wall
from cmp.experiments import ReachingScenario
from cmp.robots import RobotParams
from cmp.wall_test import wall_across_path


@dataclass(frozen=True)
class Preset:
    name: str
    description: str
    scenario: ReachingScenario


def _paper() -> ReachingScenario:
    return ReachingScenario()


PRESETS: dict[str, Preset] = {
    p.name: p
    for p in (
        Preset("paper", "Sec. 3 of the paper: 3-link arm, 8 targets on a 1 m circle, 2 s reach and return", _paper()),
        Preset(
            "four-targets", "the paper's arm with 4 targets: iterations twice as fast", ReachingScenario(n_targets=4)
        ),
        Preset(
            "vertical-gravity",
            "the arm in a vertical plane: the TP must learn to hold it against gravity",
            ReachingScenario(arm=ArmParams(gravity=True)),
        ),
        Preset(
            "slow",
            "4 s movements to 8 targets on a 0.8 m circle, angled by 22.5 deg",
            ReachingScenario(radius=0.8, period=4.0, angle_offset_deg=22.5),
        ),
    )
}


def scenario(name: str, n_targets: int | None = None, robot: RobotParams | None = None) -> ReachingScenario:
    """The scenario of a preset on ``robot`` (default the planar arm); ``n_targets`` overrides the
    paper preset's target count."""
    if name not in PRESETS:
        raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    sc = PRESETS[name].scenario
    if name == "paper" and n_targets is not None and n_targets != sc.n_targets:
        sc = replace(sc, n_targets=n_targets)
    if robot is None or robot.is_planar:
        return sc
    on = ReachingScenario.on(robot)
    paper = ReachingScenario()
    return replace(
        on,
        n_targets=sc.n_targets,
        period=sc.period,
        angle_offset_deg=sc.angle_offset_deg,
        radius=on.radius * sc.radius / paper.radius,
    )


def default_wall(sc: ReachingScenario) -> Wall:
    """Where a dropped wall goes first: across the reach to target 0, 60 % of the way (Fig. 3)."""
    return wall_across_path(sc.y0, sc.targets()[0], 0.6)
