"""Generalisation in the lab: a new or dragged target's CMP predicted from the CMP database.

    engine thread:  Setup.task() --> TaskKey --Predictor.predict(task, target)--> Predicted
                    Predicted --predicted_cmp--> the target's CMP (predicted DMP and TP) + its TP band

The engine holds a :class:`Predictor` (the database's, :mod:`app.store.lab_database`, handed to it
at start) and never touches the database itself: a prediction from an already fitted model costs
a joint path (~0.05 s: the model's TP for the predicted motion, :class:`cmp.generalisation.ModelPrior`);
the fit (0.1 s for tens of rows plus a joint path each, seconds for hundreds) is made when
the task's rows change, on the predictor's worker, and the engine waits for it at most
:data:`ENGINE_WAIT`: a longer fit is a refusal that says so (the next target gets its prediction).

:class:`TaskKey` is what makes stored CMPs comparable with the lab's (the conditions of
:mod:`cmp.generalisation` plus the dynamics conditions and the TP's kernels and learning error):
only rows of the same key are used.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from app.engine.snapshot import frozen
from cmp.controller import Gains
from cmp.generalisation import Prediction, TorquePrior
from cmp.learning import CMPParams, CompliantMovementPrimitive

BAND_SIGMAS = 2.0  # [-], the TP plot's band: mean +- this many standard deviations
ENGINE_WAIT = 1.0  # [s], the longest the engine waits for a model being fitted (tens of rows: 0.1 s)


@dataclass(frozen=True)
class TaskKey:
    """The lab's task as the database compares it: robot, start y0 [m], period [s], gains, the
    dynamics conditions (scales, payload [kg], gravity and its compensation), and the TP's number
    of kernels and learning error."""

    robot: str
    start: tuple[float, ...]
    period_s: float
    gains: Gains
    inertia_scale: float
    mass_scale: float
    payload_kg: float
    gravity: bool
    gravity_compensation: bool
    tp_kernels: int
    learning_error: str
    prior: Callable[[], TorquePrior] | None = field(default=None, compare=False, hash=False, repr=False)
    """The robot's model of this task as the prior mean of the generalisation
    (:class:`cmp.generalisation.ModelPrior`), made anew on each call for the thread that fits;
    not part of the key (the task's other fields determine it)."""


@dataclass(frozen=True, eq=False)
class Predicted:
    """A prediction from the database: the library's :class:`~cmp.generalisation.Prediction`, the
    database id of the nearest stored CMP, how many rows the model was fitted to, whether this
    call fitted it (the rows had changed), and the parameters of the nearest row's CMP (gains, TP
    and simulation parameters: a CMP of this task carries them)."""

    prediction: Prediction
    nearest_row: int
    rows: int
    refit: bool
    params: CMPParams


class Predictor(Protocol):
    """What the engine asks of the database (:class:`app.store.lab_database.LabDatabase`); both
    methods may be called from any thread."""

    def prepare(self, task: TaskKey) -> None:
        """Fit the task's model in the background if its rows changed (returns at once)."""

    def predict(
        self, task: TaskKey, target: Sequence[float], payload_kg: float | None = None, wait: float | None = None
    ) -> Predicted:
        """The CMP at target (and payload, default the task's); ParameterError with the library's
        message when it cannot be predicted (too few rows, too far outside them, a bad query), or
        when the model is not fitted within ``wait`` [s] (None: as long as the fit takes)."""


@dataclass(frozen=True)
class Generalised:
    """What a generalised target shows: the prediction's uncertainty and where it came from
    (published in the state), and its TP band along the period [N m], (K, n) each."""

    distance: float  # [-], from the nearest stored target, in the stored targets' spread
    method: str  # "gp" or "lwr", with "+model" about the robot's model (cmp.generalisation.ModelPrior)
    nearest_row: int  # database id
    rows: int  # [-], stored CMPs the model was fitted to
    tp_std_mean_Nm: float  # [N m], mean predictive std of the TP weights
    band_mean: np.ndarray  # [N m] (K, n): tau_f of the predicted TP
    band_std: np.ndarray  # [N m] (K, n): its standard deviation


def predicted_cmp(
    predicted: Predicted, n_joints: int, params: CMPParams
) -> tuple[CompliantMovementPrimitive, Generalised]:
    """The predicted CMP with the lab's parameters (its learning state: the library's choice,
    :meth:`cmp.generalisation.Prediction.primitive`), and what the target shows of it."""
    p = predicted.prediction
    c = p.primitive(n_joints, params)
    psi = c.tp.params.basis.normalized_activations(c.phi)
    mean, std = p.torque_band(psi)
    info = Generalised(
        float(p.distance),
        p.method,
        predicted.nearest_row,
        predicted.rows,
        float(np.mean(p.tp_w_std)),
        frozen(mean),
        frozen(std),
    )
    return c, info


@dataclass(frozen=True)
class TargetLearned:
    """One target's CMP as the lab learned it, for the database: its index and position [m], the
    CMP's JSON (``GET /api/cmp``), iterations learned on its present path, the RMS error [m] of its
    last execution (None when it has not executed on this path) and its learning gain and lead [s]."""

    index: int
    target: tuple[float, ...]
    cmp: dict
    iterations: int
    final_rms_error_m: float | None
    learning_gain: float
    lead_s: float
    generalised: bool  # its CMP was predicted and has not learned since


@dataclass(frozen=True)
class LearnedExport:
    """Every target's learned CMP and the task they share (:class:`app.engine.commands.ExportLearned`)."""

    task: TaskKey
    iteration: int
    targets: tuple[TargetLearned, ...]
