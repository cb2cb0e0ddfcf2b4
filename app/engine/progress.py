"""Learning progress: the completed iterations, their history and each target's learning state.

This is what a restart must keep of learning besides the CMPs themselves (:mod:`app.store.lab_state`):
the iteration count, the history (:mod:`app.engine.history`: every iteration's summary, the
recent iterations' per-target errors and divergence marks) and each target's
:class:`cmp.learning.LearningState` (adapted gain, adapted lead and last errors of Eq. 10), so that
the restarted lab continues at iteration N + 1 with the update the stopped one would have made.

A version-2 JSON state file held every entry as ``GET /api/history`` listed it then (a non-finite
error of a diverged execution is ``null``); :func:`from_json` reads it as strictly as any input.
:func:`check_progress` holds what any :class:`Progress` must satisfy (vectorised over the
summaries, entry by entry over the details window); the lab checks it again before it restores one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.engine.history import COLUMNS, DIVERGED, HistoryView
from app.engine.snapshot import HistoryEntry, TargetResult
from cmp.errors import ParameterError
from cmp.learning import CompliantMovementPrimitive, LearningState

MAX_ITERATIONS = 10_000_000  # [-], a bound against tampered files (40 B of summary per iteration in memory)


@dataclass(frozen=True, eq=False)
class Progress:
    """Iterations completed, their history (entry i is iteration i + 1) and one learning state per target."""

    iteration: int
    history: HistoryView
    learning: tuple[LearningState, ...]


def _error(value: float, allow_nan: bool, where: str) -> None:
    """An error [m] must be finite and >= 0; NaN (null in JSON) only where an execution diverged."""
    if math.isnan(value) and allow_nan:
        return
    if not (math.isfinite(value) and value >= 0):
        raise ParameterError(f"{where} must be a finite error >= 0 m, got {value!r}")


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def check_entry(h: HistoryEntry, i: int, n_targets: int) -> None:
    """Raise ParameterError unless ``h`` can be entry i (iteration i + 1) of a lab of ``n_targets``."""
    where = f"history[{i}]"
    if not _is_int(h.iteration) or h.iteration != i + 1:
        raise ParameterError(f"{where} is iteration {h.iteration!r}, expected {i + 1}")
    marks = [t.diverged is not None for t in h.targets]
    # An iteration stops at the target that diverged: only then has it fewer results than targets.
    if not (1 <= len(h.targets) <= n_targets and (len(h.targets) == n_targets or any(marks))):
        raise ParameterError(f"{where} has results of {len(h.targets)} targets, the lab has {n_targets}")
    if not isinstance(h.diverged, bool) or h.diverged != any(marks):
        raise ParameterError(f"{where}.diverged is {h.diverged!r} but its targets say {any(marks)}")
    _error(h.mean_rms_error_m, h.diverged, f"{where}.mean_rms_error_m")
    _error(h.max_error_m, h.diverged, f"{where}.max_error_m")
    for j, t in enumerate(h.targets):
        if t.diverged is not None and not (isinstance(t.diverged, str) and t.diverged):
            raise ParameterError(f"{where}.targets[{j}].diverged must be null or a reason, got {t.diverged!r}")
        _error(t.rms_error_m, t.diverged is not None, f"{where}.targets[{j}].rms_error_m")
        _error(t.max_error_m, t.diverged is not None, f"{where}.targets[{j}].max_error_m")


def check_summaries(rows: np.ndarray, first: int = 0) -> None:
    """Raise ParameterError unless every summary row (:data:`app.engine.history.COLUMNS`; row k is
    entry first + k) holds errors >= 0, finite unless the iteration diverged, and a 0/1 mark."""
    rows = np.asarray(rows, float).reshape(-1, len(COLUMNS))
    marks = rows[:, DIVERGED]
    bad_mark = ~np.isin(marks, (0.0, 1.0))
    if bad_mark.any():
        i = first + int(np.argmax(bad_mark))
        raise ParameterError(f"history[{i}].diverged must be 0 or 1, got {marks[i - first]!r}")
    errors = rows[:, :DIVERGED]
    ok = (np.isfinite(errors) & (errors >= 0)) | (np.isnan(errors) & (marks[:, None] == 1.0))
    if not ok.all():
        k, c = np.argwhere(~ok)[0]
        raise ParameterError(f"history[{first + k}].{COLUMNS[c]} must be a finite error >= 0 m, got {errors[k, c]!r}")


def check_progress(p: Progress, n_targets: int) -> None:
    """Raise ParameterError unless ``p`` is progress a lab of ``n_targets`` targets could have made."""
    if not _is_int(p.iteration) or not 0 <= p.iteration <= MAX_ITERATIONS:
        raise ParameterError(f"iteration must be an integer in [0, {MAX_ITERATIONS}], got {p.iteration!r}")
    if len(p.history) != p.iteration:
        raise ParameterError(f"the history has {len(p.history)} entries for {p.iteration} iterations")
    if len(p.learning) != n_targets:
        raise ParameterError(f"{len(p.learning)} learning states for {n_targets} targets")
    h = p.history
    first = h.details_from - 1
    check_summaries(h.rows(0, first))
    for k, (entry, _) in enumerate(h.window):
        check_entry(entry, first + k, n_targets)


# --- the version-2 JSON state file's form ----------------------------------------------------------
def learning_json(p: Progress) -> list[dict[str, Any]]:
    return [
        {"gain": s.gain, "last_error": None if s.last_error is None else s.last_error.tolist(), "lead": s.lead}
        for s in p.learning
    ]


def _number(v: Any, where: str) -> float:
    """A JSON number (null: NaN, as the REST history writes a diverged run's non-finite error)."""
    if v is None:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ParameterError(f"{where} must be a number, got {v!r}")
    return float(v)


def entry_from_json(d: Any, i: int) -> HistoryEntry:
    where = f"history[{i}]"
    if not isinstance(d, dict) or not isinstance(d.get("targets"), list):
        raise ParameterError(f"{where} must be an object with a list of targets")
    targets = []
    for j, t in enumerate(d["targets"]):
        if not isinstance(t, dict):
            raise ParameterError(f"{where}.targets[{j}] must be an object")
        w = f"{where}.targets[{j}]"
        targets.append(TargetResult(_number(t["rms_error_m"], w), _number(t["max_error_m"], w), t["diverged"]))
    rms = np.array([t.rms_error_m for t in targets])  # std and worst: absent in version-2 files
    std, worst = (float(np.std(rms)), float(np.max(rms))) if targets else (math.nan, math.nan)
    return HistoryEntry(
        d["iteration"],
        _number(d["mean_rms_error_m"], where),
        _number(d["max_error_m"], where),
        tuple(targets),
        d["diverged"],
        std,
        worst,
    )


def from_json(data: dict[str, Any], n_targets: int) -> Progress:
    """The progress of a state file (keys ``iteration``, ``history``, ``learning``), checked by
    :func:`check_progress`; ParameterError (or KeyError for a missing key) says what is wrong."""
    history, learning = data["history"], data["learning"]
    if not isinstance(history, list) or not isinstance(learning, list):
        raise ParameterError("history and learning must be lists")
    if len(history) > MAX_ITERATIONS:
        raise ParameterError(f"the history has {len(history)} entries, more than {MAX_ITERATIONS}")
    states = []
    for j, s in enumerate(learning):
        if not isinstance(s, dict):
            raise ParameterError(f"learning[{j}] must be an object")
        e = None if s["last_error"] is None else np.array(s["last_error"], float)
        lead = s.get("lead")  # absent in files saved before the lead adapted: the TP's initial lead
        lead = None if lead is None else _number(lead, f"learning[{j}].lead")
        states.append(LearningState(_number(s["gain"], f"learning[{j}].gain"), e, lead))
    entries = [entry_from_json(d, i) for i, d in enumerate(history)]
    for i, h in enumerate(entries):
        check_entry(h, i, n_targets)
    p = Progress(data["iteration"], HistoryView.of(entries), tuple(states))
    check_progress(p, n_targets)
    return p


def restore_learning(cmps: Sequence[CompliantMovementPrimitive], states: Sequence[LearningState]) -> None:
    """Each CMP learns on from its saved state, all or nothing: if one does not fit (shape,
    bounds), ParameterError is raised and every CMP keeps the state it had."""
    before = [c.learning_state() for c in cmps]
    try:
        for c, state in zip(cmps, states):
            c.restore_learning_state(state)
    except ParameterError:
        for c, state in zip(cmps, before):
            c.restore_learning_state(state)
        raise
