"""The generalisation experiment of ``cmp-lab reproduce`` (README, *Generalisation*): a database of
the reaching run's learned CMPs, then held-out targets learned from the predicted CMP, from the
nearest stored CMP and from zero TPs.

- :func:`database_from_reaching`: the stored CMPs of a :class:`~cmp.experiments.ReachingResult`
  (the CMPs before the change of dynamics, no learning twice).
- :func:`held_out`: the held-out target sets, by default the scenario's targets turned by half
  their spacing (22.5 deg for 8) on the same circle, and the same angles on a circle of 0.7 x the radius.
- :func:`run_generalisation`: every start of :data:`STARTS` at every held-out target, ``iterations``
  learning iterations each (the first try is iteration 1, an execution before any learning at that
  target), and the wall of :mod:`cmp.wall_test` hit by the predicted CMP on its first try and by the
  CMP learned from zero at its last.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from cmp.errors import ParameterError
from cmp.experiments import ReachingResult
from cmp.generalisation import Generaliser, ModelPrior, Prediction, StoredCMP, query_of
from cmp.learning import CompliantMovementPrimitive, batch_steps, drain, iterate_batch
from cmp.scenario import ReachingScenario
from cmp.task_regression import RegressorParams
from cmp.wall_test import check_clear_at_start, wall_across_path

STARTS = ("predicted", "predicted_lwr", "predicted_no_model", "model", "nearest", "zero")
"""How a held-out target's CMP starts: the GP's prediction (DMP and TP) about the robot's model
identified from the database's TPs (:class:`cmp.generalisation.ModelPrior`), locally weighted
regression's about the same model, the GP's from the TPs alone (no model), that identified model's
TP alone (no regression), the TP of the stored CMP nearest the target (with its covariances) on the
target's own DMP, and zero TPs on the target's own DMP (as the paper learns). The model and
no-model starts say what each part of the prediction brings."""


INNER_RADIUS = 0.7
"""[-], the second held-out set's radius as a fraction of the scenario's (0.7 m on the paper's 1 m)."""


def database_from_reaching(scenario: ReachingScenario, reaching: ReachingResult) -> list[StoredCMP]:
    """One stored CMP per target of the reaching run: its DMP, and the TP weights and covariances
    it had before the change of dynamics."""
    if not reaching.tp_P_pre_bump:
        raise ParameterError("this reaching result kept no TP covariances (run it with cmp.experiments.run_reaching)")
    arm = scenario.make_robot()
    return [
        StoredCMP(query_of(t), scenario.primitive(t, arm.n).dmp, w, P)
        for t, w, P in zip(reaching.targets, reaching.tp_weights_pre_bump, reaching.tp_P_pre_bump)
    ]


def held_out(scenario: ReachingScenario) -> dict[str, ReachingScenario]:
    """The held-out target sets: ``offset`` (turned by half the targets' spacing, same circle) and
    ``inner`` (the same angles as the database's, at :data:`INNER_RADIUS` x the radius)."""
    turn = 180.0 / scenario.n_targets
    return {
        "offset": replace(scenario, angle_offset_deg=scenario.angle_offset_deg + turn),
        "inner": replace(scenario, radius=INNER_RADIUS * scenario.radius),
    }


@dataclass(frozen=True, eq=False)
class HeldOutResult:
    """One held-out set: per start of :data:`STARTS`, the RMS error [m] of every iteration and target
    (iterations, T); the GP's predictions; the wall impulse [N s] of the predicted CMP's first try
    and of the CMP learned from zero after the last iteration, per target (NaN where the wall
    would cut the arm at its start, :func:`cmp.wall_test.check_clear_at_start`)."""

    name: str
    targets: np.ndarray
    rms: dict[str, np.ndarray]
    predictions: list[Prediction]
    first_try_impulse: np.ndarray
    learned_impulse: np.ndarray


@dataclass(frozen=True, eq=False)
class GeneralisationResult:
    n_database: int
    sets: list[HeldOutResult]
    gp: Generaliser
    lwr: Generaliser

    def rms(self, start: str) -> np.ndarray:
        """Every held-out target's error per iteration [m], (iterations, all targets)."""
        return np.hstack([s.rms[start] for s in self.sets])


Progress = Callable[[int, int], None]


def run_generalisation(
    scenario: ReachingScenario,
    database: Sequence[StoredCMP],
    iterations: int = 10,
    sets: dict[str, ReachingScenario] | None = None,
    progress: Progress | None = None,
    wall_fraction: float = 0.6,
) -> GeneralisationResult:
    """Learn every held-out target from every start of :data:`STARTS` (module docstring)."""
    if iterations < 2:
        raise ParameterError("iterations must be at least 2 (the first try and one update)")
    arm = scenario.make_robot()
    q0 = scenario.initial_configuration(arm)
    model = ModelPrior(arm, q0, scenario.cmp).fit(database)  # the model identified from the database's TPs, once
    gp = Generaliser(database, RegressorParams(method="gp"), model)
    lwr = Generaliser(database, RegressorParams(method="lwr"), model)
    data_only = Generaliser(database, RegressorParams(method="gp"))
    out = []
    sets = held_out(scenario) if sets is None else sets
    total, done = iterations * len(STARTS) * sum(s.n_targets for s in sets.values()), 0
    for name, held in sets.items():
        targets = held.targets()
        preds = [gp.predict(query_of(t)) for t in targets]
        starts: dict[str, list[CompliantMovementPrimitive]] = {
            "predicted": [p.primitive(arm.n, held.cmp) for p in preds],
            "predicted_lwr": [lwr.predict(query_of(t)).primitive(arm.n, held.cmp) for t in targets],
            "predicted_no_model": [data_only.predict(query_of(t)).primitive(arm.n, held.cmp) for t in targets],
            "model": [],
            "nearest": [],
            "zero": [held.primitive(t, arm.n) for t in targets],
        }
        for p in preds:  # the model's TP for the predicted motion (the target's own), the prediction's P
            starts["model"].append(
                replace(p, tp_w=model(p.dmp), tp_w_std=np.zeros_like(p.tp_w)).primitive(arm.n, held.cmp)
            )
        for t, p in zip(targets, preds):
            c, near = held.primitive(t, arm.n), database[p.nearest]
            c.tp.set_state(near.tp_w, near.tp_P if near.tp_P is not None else c.tp.P)
            starts["nearest"].append(c)
        walls = [_wall(arm, q0, held, t, wall_fraction) for t in targets]
        first_impulse = _impulses(starts["predicted"], arm, q0, walls)
        every = [c for s in STARTS for c in starts[s]]
        rms = np.full((iterations, len(every)), np.nan)
        for i in range(iterations):
            for j, ex in enumerate(iterate_batch(every, arm, q0)):
                rms[i, j] = np.inf if ex.diverged is not None else ex.rms_error
            done += len(every)
            if progress:
                progress(done, total)
        T = len(targets)
        out.append(
            HeldOutResult(
                name,
                targets,
                {s: rms[:, k * T : (k + 1) * T] for k, s in enumerate(STARTS)},
                preds,
                first_impulse,
                _impulses(starts["zero"], arm, q0, walls),
            )
        )
    return GeneralisationResult(len(database), out, gp, lwr)


def _wall(arm, q0: np.ndarray, held: ReachingScenario, target: np.ndarray, fraction: float):
    wall = wall_across_path(held.y0, target, fraction, stiffness=1e5, damping=200.0)  # cmp.wall_test's defaults
    try:
        check_clear_at_start(wall, arm, q0)
    except ParameterError:
        return None
    return wall


def _impulses(primitives: list[CompliantMovementPrimitive], arm, q0: np.ndarray, walls: list) -> np.ndarray:
    """The wall impulse [N s] of each CMP as it is now (no learning), NaN where there is no wall."""
    ok = [k for k, w in enumerate(walls) if w is not None]
    out = np.full(len(primitives), np.nan)
    if ok:
        for k, ex in zip(ok, drain(batch_steps([primitives[k] for k in ok], arm, q0, [walls[k] for k in ok]))):
            out[k] = ex.impulse
    return out


def iterations_to(rms: np.ndarray, level: float) -> int | None:
    """First iteration (1-based; the first try is 1) whose mean RMS over targets is at or below level."""
    hit = np.flatnonzero(rms.mean(axis=1) <= level)
    return int(hit[0]) + 1 if hit.size else None


__all__ = [
    "INNER_RADIUS",
    "STARTS",
    "GeneralisationResult",
    "HeldOutResult",
    "database_from_reaching",
    "held_out",
    "iterations_to",
    "run_generalisation",
]
