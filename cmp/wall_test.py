"""The unforeseen wall of Sec. 3 of [Petric2014]_ (Fig. 3 right): the learned CMP against high-gain
feedback, the same law (Eq. 8) without TP and with stiffer task gains.

- :func:`collision_test`: a given CMP against the baseline, at the CMP's own control period (the
  most accurate feedback-only gains, stiffness and damping, that keep a gain margin of 2 and
  survive the wall, :func:`cmp.high_gain.tune_high_gain`) or at another one.
- :func:`run_wall`: learn (or load) one target's CMP of a :class:`~cmp.experiments.ReachingScenario`,
  then run the collision test.
- :func:`collision_tests`, :func:`run_walls`: the same against baselines at several control
  steps (``cmp-lab reproduce``'s 10 ms and 1 kHz), the CMP's own runs made once for all;
  :func:`iter_collision_tests` gives each result as soon as it is computed (of a
  :func:`target_cmp`).

The baseline and its gain search are :mod:`cmp.high_gain` (its names are re-exported here).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from cmp.contact import Wall
from cmp.controller import Gains
from cmp.errors import ParameterError
from cmp.execution import Execution
from cmp.experiments import ReachingScenario
from cmp.high_gain import DAMPINGS, GAIN_MARGIN, SOFTER, _search, stiffer, stiffest_with_margin, tune_high_gain
from cmp.learning import CompliantMovementPrimitive, batch_steps, drain
from cmp.robot import Robot
from cmp.simulation import SimParams


@dataclass(frozen=True, eq=False)
class WallResult:
    """The collision test: one wall, the CMP and the high-gain controller (Fig. 3 right).

    high_gain_gains: the baseline's gains; control_period: its control step [s] (the CMP's own
    0.01 s unless asked otherwise). accuracy_matched: whether the baseline tracks at least as
    well as the CMP in free space; when no controller that is stable with the gain margin does,
    it is the most accurate one that is, and this is False. gain_margin: the factor by which every
    baseline gain could still be multiplied with the sampled loop stable (None: not checked).
    """

    wall: Wall
    cmp: Execution
    high_gain: Execution
    cmp_free: Execution
    high_gain_free: Execution
    high_gain_gains: Gains
    control_period: float
    accuracy_matched: bool
    gain_margin: float | None

    @property
    def ratio(self) -> float:
        """Impulse of the high-gain controller over the CMP's."""
        return self.high_gain.impulse / max(self.cmp.impulse, 1e-12)


def wall_across_path(y0: ArrayLike, target: ArrayLike, fraction: float = 0.6, **kw) -> Wall:
    """A wall perpendicular to the straight reach, ``fraction`` of the way from y0 to target."""
    y0, target = np.asarray(y0, float), np.asarray(target, float)
    d = (target - y0) / np.linalg.norm(target - y0)
    return Wall(point=tuple(y0 + fraction * (target - y0)), normal=tuple(-d), **kw)


def check_clear_at_start(wall: Wall, arm: Robot, q0: np.ndarray) -> None:
    """Refuse (ParameterError) a wall that the arm's contact points are already behind at its
    start posture: an unforeseen wall is one the arm meets during the movement. A 3-D wall is an
    infinite plane, and one across a reach can cut through the links behind the hand (the Panda's
    elbow, for a reach up and to the side); both controllers would then push on it from the first
    step, and their impulse ratio would measure that, not a collision."""
    distance = wall.signed_distance(arm.link_tips(np.asarray(q0, float)[None])[0])
    if np.any(distance <= 0):
        k = int(np.argmin(distance))
        raise ParameterError(
            f"the wall cuts the arm at its start posture (contact point {k + 1} of {len(distance)} is "
            f"{-distance[k]:.3f} m behind it): an unforeseen wall must be met during the movement"
        )


HIGH_GAIN_1KHZ = SimParams(dt=0.001, substeps=1)
"""A 1 kHz control step for the second, labelled comparison (``wall_1khz``): pure feedback stiff
enough to match the CMP's sub-millimetre tracking needs it, which favours the baseline."""


def run_wall(
    scenario: ReachingScenario | None = None,
    target: int = 0,
    iterations: int = 25,
    tp_weights: np.ndarray | None = None,
    fraction: float = 0.6,
    stiffness: float = 1e5,
    damping: float = 200.0,
    baseline_sim: SimParams | None = None,
) -> WallResult:
    """Learn (or load) the CMP of one target, then hit a wall with it and with high gains
    (:func:`collision_test`)."""
    return run_walls(scenario, target, iterations, tp_weights, fraction, stiffness, damping, [baseline_sim])[0]


def run_walls(
    scenario: ReachingScenario | None = None,
    target: int = 0,
    iterations: int = 25,
    tp_weights: np.ndarray | None = None,
    fraction: float = 0.6,
    stiffness: float = 1e5,
    damping: float = 200.0,
    baseline_sims: Sequence[SimParams | None] = (None, HIGH_GAIN_1KHZ),
) -> list[WallResult]:
    """:func:`run_wall` for one CMP against baselines at several control steps
    (:func:`collision_tests`; by default ``wall`` and ``wall_1khz`` of ``cmp-lab reproduce``)."""
    cmp_, arm, q0, goal = target_cmp(scenario, target, iterations, tp_weights)
    return collision_tests(cmp_, arm, q0, goal, fraction, stiffness, damping, baseline_sims)


def target_cmp(
    scenario: ReachingScenario | None = None,
    target: int = 0,
    iterations: int = 25,
    tp_weights: np.ndarray | None = None,
) -> tuple[CompliantMovementPrimitive, Robot, np.ndarray, np.ndarray]:
    """One target's CMP of the scenario, learned for ``iterations`` from zero TPs or loaded with
    ``tp_weights``, with its arm, start posture and goal: what the collision tests take."""
    sc = scenario or ReachingScenario()
    arm = sc.make_robot()
    q0 = sc.initial_configuration(arm)
    goal = sc.targets()[target]
    cmp_ = sc.primitive(goal, arm.n)
    if tp_weights is not None:
        cmp_.tp.set_state(tp_weights, cmp_.tp.P)
    else:
        for _ in range(iterations):
            cmp_.iterate(arm, q0)
    return cmp_, arm, q0, goal


def collision_test(
    cmp_: CompliantMovementPrimitive,
    arm: Robot,
    q0: np.ndarray,
    goal: ArrayLike,
    fraction: float = 0.6,
    stiffness: float = 1e5,
    damping: float = 200.0,
    baseline_sim: SimParams | None = None,
) -> WallResult:
    """Fig. 3 (right) for a given CMP: a wall across its reach (from the DMP's start to goal),
    hit by the CMP and by high-gain feedback (the same law, Eq. 8, without TP).

    By default the baseline runs at the CMP's own control step and is the softest one that
    tracks at least as well in free space among those whose sampled loop keeps a gain margin of
    :data:`GAIN_MARGIN` and which survive this wall (else the most accurate of those;
    :func:`tune_high_gain`). With
    ``baseline_sim`` (e.g. :data:`HIGH_GAIN_1KHZ`) it runs at that step, accuracy-matched, with
    no margin bound beyond valid gains.
    """
    return collision_tests(cmp_, arm, q0, goal, fraction, stiffness, damping, [baseline_sim])[0]


def collision_tests(
    cmp_: CompliantMovementPrimitive,
    arm: Robot,
    q0: np.ndarray,
    goal: ArrayLike,
    fraction: float = 0.6,
    stiffness: float = 1e5,
    damping: float = 200.0,
    baseline_sims: Sequence[SimParams | None] = (None,),
) -> list[WallResult]:
    """:func:`collision_test` against one baseline per entry of ``baseline_sims``, the CMP's own
    runs (free and against the wall) made once for all of them."""
    return list(iter_collision_tests(cmp_, arm, q0, goal, fraction, stiffness, damping, baseline_sims))


def iter_collision_tests(
    cmp_: CompliantMovementPrimitive,
    arm: Robot,
    q0: np.ndarray,
    goal: ArrayLike,
    fraction: float = 0.6,
    stiffness: float = 1e5,
    damping: float = 200.0,
    baseline_sims: Sequence[SimParams | None] = (None,),
) -> Iterator[WallResult]:
    """:func:`collision_tests` one baseline at a time. The wall is checked (ParameterError) and
    the CMP's runs made before the first result is asked for, so the error comes at the call."""
    wall = wall_across_path(cmp_.dmp.y0, goal, fraction, stiffness=stiffness, damping=damping)
    check_clear_at_start(wall, arm, q0)
    cmp_free, cmp_wall = drain(batch_steps([cmp_, cmp_], arm, q0, [None, wall]))  # free and walled, one batch

    def results() -> Iterator[WallResult]:
        for baseline_sim in baseline_sims:
            sim = baseline_sim or cmp_.params.sim
            margin = GAIN_MARGIN if baseline_sim is None else None
            baseline = cmp_.feedback_only(cmp_.params.gains, sim)
            found = _search(baseline, arm, q0, cmp_free.rms_error, cmp_.params.gains, 16, 8, 2, margin, wall)
            # the search ran the chosen gains in free space or against the wall or both: run only what it did not
            missing = [w for w, ex in ((None, found.free), (wall, found.walled)) if ex is None]
            gains = [found.gains] * len(missing)
            ran = iter(drain(batch_steps([baseline] * len(missing), arm, q0, missing, gains)) if missing else [])
            hg_free = found.free if found.free is not None else next(ran)
            hg_wall = found.walled if found.walled is not None else next(ran)
            yield WallResult(
                wall, cmp_wall, hg_wall, cmp_free, hg_free, found.gains, sim.dt, found.matched, found.margin
            )

    return results()


__all__ = [
    "DAMPINGS",
    "GAIN_MARGIN",
    "SOFTER",
    "HIGH_GAIN_1KHZ",
    "WallResult",
    "check_clear_at_start",
    "collision_test",
    "collision_tests",
    "iter_collision_tests",
    "run_wall",
    "run_walls",
    "stiffest_with_margin",
    "target_cmp",
    "stiffer",
    "tune_high_gain",
    "wall_across_path",
]
