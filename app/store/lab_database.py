"""The lab's CMP database: one :class:`~app.store.cmp_database.CMPDatabase` file (``--database``)
shared by the REST routes, the viewer and the engine's generalisation, and the models fitted to it.

    routes, viewer   --add_learned / library_* / rows-->  LabDatabase --(one lock)--> SQLite file
    engine thread    --predict(task, target)-->           the task's fitted Generaliser (cached)

**Who touches the file.** Every use of the file holds one lock (SQLite connections are not shared
across threads unguarded), and every write counts a version. A save of a few rows is milliseconds.
The engine asks only :meth:`LabDatabase.predict`, which reads nothing while the database's
version is the one its model was checked at; after a write it looks at the ids of the task's rows
(one small query) and fits the model again only when they changed (:meth:`CMPDatabase.compatible_ids`).
:meth:`prepare` makes that fit on a worker thread beforehand (the engine calls it when the
Generalise switch goes on or the task changes, the routes after a write), so that a drag finds the
model fitted; a prediction that meets a fit under way waits for it rather than fitting twice.

**Which rows a prediction uses.** The unnamed rows (the CMPs stored by ``add-learned``) of the
lab's task: same robot, start, period and gains (:meth:`CMPDatabase.compatible`), same inertia and
mass scales, gravity and its compensation (rows that do not say are left out), same number of TP
kernels and learning error. The payload is a query input: rows of several payloads are
generalised across; rows that all share one payload refuse a query of another (the library says
so). Named rows are the CMP library (a user's saved CMPs, ``/api/library``): they live in the same
file and are listed with the rest, but are not generalised from, because a name marks a CMP kept
for itself, often before it has learned, and saving one would otherwise also change every prediction.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from app.engine.cmp_io import build_cmp
from app.engine.generalise import LearnedExport, Predicted, TaskKey
from app.store.cmp_database import CMPDatabase, Learned, Row, Task
from app.store.library import check_name
from cmp.errors import CMPError, ParameterError
from cmp.generalisation import Generaliser, query_of
from cmp.learning import CMPParams
from cmp.simulation import SimParams
from cmp.task_regression import RegressorParams

T = TypeVar("T")
DATABASE_NAME = "cmps.sqlite"  # in the folder of the lab's data, next to the JSON library


def default_path() -> Path:
    """``$XDG_DATA_HOME/cmp-lab/cmps.sqlite`` (``~/.local/share/cmp-lab/cmps.sqlite``)."""
    from app.store.library import default_folder

    return default_folder().parent / DATABASE_NAME


@dataclass(frozen=True, eq=False)
class _Fitted:
    generaliser: Generaliser
    row_ids: tuple[int, ...]  # database id of each sample, in the generaliser's order
    params: tuple[CMPParams, ...]  # each sample's gains, TP and simulation parameters
    lock: threading.Lock = field(default_factory=threading.Lock)  # its prior's robot: one prediction at a time


class _Superseded(Exception):
    """A queued fit whose rows changed again before it ran (its waiters ask for the newer one)."""


@dataclass(eq=False)
class _Model:
    version: int  # the database version at which its rows were last seen unchanged
    ids: tuple[int, ...]  # the task's candidate rows then (compatible_ids)
    future: Future  # -> _Fitted, or the reason it cannot be fitted


def task_row(key: TaskKey, cmp_json: dict[str, Any], target: Sequence[float]) -> Task:
    """The database's task of a CMP of the lab: its own start and period (a taught path may have
    moved them), the lab's robot, gains and dynamics conditions."""
    dmp = cmp_json["dmp"]
    return Task(
        key.robot,
        tuple(target),
        tuple(dmp["y0"]),
        2.0 * math.pi / float(dmp["omega"]),
        key.payload_kg,
        key.inertia_scale,
        key.mass_scale,
        key.gains,
        key.gravity,
        key.gravity_compensation,
    )


def learned_items(export: LearnedExport) -> tuple[list[Learned], list[tuple[int, str]]]:
    """The rows ``add-learned`` stores, and the targets it leaves out with the reason: a target that
    has not learned on its present path (just moved, or predicted and not executed since)."""
    items, skipped = [], []
    for t in export.targets:
        if t.iterations == 0:
            why = "its CMP is a prediction, not learned yet" if t.generalised else "not learned on its present path yet"
            skipped.append((t.index, why))
            continue
        task = task_row(export.task, t.cmp, t.target)
        items.append(Learned(task, t.cmp, t.iterations, t.final_rms_error_m, t.learning_gain, t.lead_s))
    return items, skipped


def _same_conditions(r: Row, key: TaskKey) -> bool:
    t, tp = r.task, r.cmp["tp"]["params"]
    return (
        r.name is None
        and t.gains == key.gains
        and math.isclose(t.inertia_scale, key.inertia_scale, rel_tol=1e-9)
        and math.isclose(t.mass_scale, key.mass_scale, rel_tol=1e-9)
        and t.gravity is key.gravity
        and t.gravity_compensation is key.gravity_compensation
        and tp.get("n_kernels") == key.tp_kernels
        and tp.get("learning_error") == key.learning_error
    )


def _params_of(r: Row) -> CMPParams:
    loaded, sim = build_cmp(r.cmp), r.cmp.get("sim")
    return CMPParams(loaded.gains, loaded.tp_params, SimParams(sim["dt"], sim["substeps"]) if sim else SimParams())


class LabDatabase:
    """The lab's database file and the generalisation models fitted to it (module docstring).
    Every method may be called from any thread."""

    def __init__(self, path: Path | str, params: RegressorParams | None = None):
        self.path = Path(path)
        self.params = params or RegressorParams()
        self._db = CMPDatabase(self.path)  # DatabaseError: not SQLite, or of a newer lab
        self._lock = threading.RLock()  # around every use of the file
        self._version = 0  # [-], writes so far
        self._models: dict[TaskKey, _Model] = {}
        self._models_lock = threading.Lock()
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="cmp-generalise")
        self.fits = 0  # [-], models fitted so far

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
        with self._lock:
            self._db.close()

    # --- the file ------------------------------------------------------------------------------------
    def read(self, fn: Callable[[CMPDatabase], T]) -> T:
        """fn(database) under the lock."""
        with self._lock:
            return fn(self._db)

    def write(self, fn: Callable[[CMPDatabase], T]) -> T:
        """fn(database) under the lock; the models of the tasks it changed are refitted when next used."""
        with self._lock:
            try:
                return fn(self._db)
            finally:
                self._version += 1

    def add_learned(self, export: LearnedExport) -> tuple[list[Row], list[tuple[int, str]]]:
        """Store every target's learned CMP in one transaction; the rows added and the targets left out."""
        items, skipped = learned_items(export)
        rows = self.write(lambda db: [db.get(i) for i in db.add_many(items)])
        self.prepare(export.task)
        return rows, skipped

    # --- the library: named rows ------------------------------------------------------------------------
    def library_put(self, name: str, key: TaskKey, cmp_json: dict[str, Any], target: Sequence[float]) -> Row:
        check_name(name)
        item = Learned(task_row(key, cmp_json, target), cmp_json, name=name)
        return self.write(lambda db: db.get(db.put_named(item)))

    def library_get(self, name: str) -> Row:
        """The named row (KeyError if there is none)."""
        return self.read(lambda db: db.get_named(check_name(name)))

    def library_delete(self, name: str) -> None:
        self.write(lambda db: db.delete_named(check_name(name)))

    def library(self) -> list[tuple[str, float, int]]:
        return self.read(lambda db: db.named())

    # --- generalisation ----------------------------------------------------------------------------------
    def prepare(self, task: TaskKey) -> None:
        """Fit the task's model on the worker if its rows changed (returns at once)."""
        self._model(task, background=True)

    def predict(
        self, task: TaskKey, target: Sequence[float], payload_kg: float | None = None, wait: float | None = None
    ) -> Predicted:
        """The CMP at ``target`` for the lab's task (and ``payload_kg``, default the task's), from
        the task's rows; ParameterError with the library's message when there is none to give.
        ``wait``: fit on the worker and wait at most this long [s] (the engine's bound;
        ParameterError saying so, the fit goes on); None: fit on the calling thread if need be."""
        d = len(task.start)
        t = np.asarray(target, float).ravel()
        if t.shape != (d,):
            raise ParameterError(f"a target of {task.robot} has {d} numbers, got {t.size}")
        if not np.all(np.isfinite(t)) or (payload_kg is not None and not math.isfinite(payload_kg)):
            raise ParameterError(f"a query must be finite, got {t.tolist()}")
        refit = False
        while True:  # a background fit that a newer write superseded is skipped: then ask again
            fut, fitted = self._model(task, background=wait is not None)
            refit = refit or fitted or not fut.done()  # fitted for this call, or a fit under way waited for
            try:
                model: _Fitted = fut.result(wait)
                break
            except _Superseded:
                continue
            except FutureTimeout:
                raise ParameterError(
                    f"the model of this task's stored CMPs is still being fitted (longer than {wait:g} s); "
                    "a target added or dragged once it is done gets its prediction"
                ) from None
            except CMPError:
                raise
            except Exception as exc:  # noqa: BLE001 - a failing file is said, not a traceback
                raise ParameterError(f"the CMP database {self.path} failed: {type(exc).__name__}: {exc}") from None
        q = query_of(t, task.payload_kg if payload_kg is None else payload_kg)
        with model.lock:  # the engine and a request may predict at once; the prior's robot is one
            p = model.generaliser.predict(q)
        return Predicted(p, model.row_ids[p.nearest], len(model.row_ids), refit, model.params[p.nearest])

    def _model(self, task: TaskKey, background: bool) -> tuple[Future, bool]:
        """The future of the task's model and whether this call (re)fits it: inline, or on the worker."""
        with self._models_lock:
            m = self._models.get(task)
            if m is not None and m.version == self._version:
                return m.future, False
            version, ids = self.read(
                lambda db: (self._version, tuple(db.compatible_ids(task.robot, task.start, task.period_s)))
            )
            if m is not None and m.ids == ids:
                m.version = version
                return m.future, False
            fut: Future = Future()
            self._models[task] = _Model(version, ids, fut)
        if background:
            self._pool.submit(self._fit, task, fut, True)
        else:
            self._fit(task, fut)
        return fut, True

    def _fit(self, task: TaskKey, fut: Future, background: bool = False) -> None:
        if background:
            with self._models_lock:
                m = self._models.get(task)
                if m is None or m.future is not fut:  # a later write queued another fit: this one is moot
                    fut.set_exception(_Superseded())
                    return
        try:
            candidates = self.read(lambda db: db.compatible(task.robot, task.start, task.period_s))
            rows = [r for r in candidates if _same_conditions(r, task)]
            if candidates and not rows:
                raise ParameterError(
                    f"the database holds {len(candidates)} CMPs of {task.robot} from this start and period, none "
                    "learned with the lab's gains, dynamics conditions, TP kernels and learning error (or all are "
                    "named library entries): nothing to generalise from"
                )
            prior = task.prior() if task.prior is not None else None  # the robot's model, identified from the rows
            gen = Generaliser(CMPDatabase.stored_cmps(rows, with_payload=True), self.params, prior)
            self.fits += 1
            fut.set_result(_Fitted(gen, tuple(r.id for r in rows), tuple(_params_of(r) for r in rows)))
        except Exception as exc:  # noqa: BLE001 - whoever waits for the model gets the reason
            fut.set_exception(exc)
