"""One run of a sweep, in a worker: a ``cmp-lab reproduce --no-figures`` experiment made into one
row (:func:`run_row`). Everything a run can do wrong becomes the row's ``status`` and ``error``:

    ok        the experiment ran, every execution finished
    diverged  it ran, and an execution diverged (its numbers are in the row, with inf/None where
              the diverged target's are unbounded); error: the first one, where and why
    error     it raised; error: the exception
    crashed   its worker process died twice running it (set by the backend, :mod:`.backends`)

A run is deterministic: its row, but for its times and host (:func:`deterministic`), is the same
bit for bit on any backend (floats are written with ``repr``, which round-trips).
"""

from __future__ import annotations

import contextlib
import io
import math
import socket
import time
from collections.abc import Callable
from typing import Any

from app.sweep.grid import RunSpec, reproduce_parser
from app.sweep.hook import LearnedCMPs
from app.sweep.version import code_version

Experiment = Callable[[RunSpec, bool], tuple[dict, "LearnedCMPs | None"]]
"""(spec, with_cmps) -> (metrics.json dict, the learned CMPs if asked): what a worker runs."""

META = ("run_id", "status", "error", "warning", "seconds", "host", "code")
"""The columns of every row besides its parameters and metrics."""


class _NoBar:
    """The progress bar ``reproduce`` updates, silent: a worker's progress is its row."""

    n = 0

    def update(self, k: int = 1) -> None:
        self.n += k

    def set_description(self, _: str) -> None:
        pass


def reproduce(spec: RunSpec, with_cmps: bool = False) -> tuple[dict, LearnedCMPs | None]:
    """The reproduce experiment of ``spec``, in this process only (a sweep's parallelism is its
    runs; reproduce's numbers are the same on any number of its own workers): its ``metrics.json``
    dict, and its learned CMPs when asked."""
    from app.reproduce import _one_law, scenario_from_args
    from app.reproduce.pipeline import Pipeline

    class Kept(Pipeline):
        """The serial pipeline, keeping what it ran (the learned CMPs are in its reaching result)."""

        def run(self, *args, **kwargs):
            self.outcome, drawn = super().run(*args, **kwargs)
            return self.outcome, drawn

    args = reproduce_parser().parse_args([*spec.argv, "--no-figures"])
    pipeline = Kept(1)
    try:
        m, _ = _one_law(args, args.law, _NoBar(), pipeline, None)
    finally:
        pipeline.close()
    learned = LearnedCMPs.of(spec, scenario_from_args(args), pipeline.outcome.reaching) if with_cmps else None
    return m, learned


def run_row(
    spec: RunSpec, experiment: Experiment = reproduce, with_cmps: bool = False
) -> tuple[dict[str, Any], LearnedCMPs | None]:
    """Run ``spec`` and make its row: id, parameters, status, error, warnings (what the run printed
    on stderr), seconds, host, the code's fingerprint, then every numeric figure of its metrics,
    flattened."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {"run_id": spec.run_id, **dict(spec.params)}
    err = io.StringIO()
    learned = None
    try:
        with contextlib.redirect_stderr(err):
            m, learned = experiment(spec, with_cmps)
    except Exception as exc:  # a failed run is a row; the sweep goes on
        status, error, figures = "error", f"{type(exc).__name__}: {exc}", {}
    else:
        why = first_divergence(m)
        status, error, figures = ("diverged" if why else "ok"), why or "", flatten(m)
        figures.pop("seconds", None)  # the row's own seconds say it
    row |= {
        "status": status,
        "error": error,
        "warning": " | ".join(line.strip() for line in err.getvalue().splitlines() if line.strip()),
        "seconds": time.perf_counter() - t0,
        "host": socket.gethostname(),
        "code": code_version(),  # what computed it (app.sweep.version)
    }
    return row | {k: v for k, v in figures.items() if k not in row}, learned


def deterministic(row: dict[str, Any]) -> dict[str, Any]:
    """A row without what differs between two runs of it: its times (``seconds``,
    ``generalisation.seconds``, ...) and its host. The rest is the same bit for bit on any backend."""
    return {k: v for k, v in row.items() if k != "host" and k != "seconds" and not k.endswith(".seconds")}


def first_divergence(m: dict) -> str | None:
    """Where and why the first execution diverged: 'iteration 3: target 2 diverged: ...'."""
    for r in m.get("iterations", []):
        if r.get("diverged"):
            return f"iteration {r['iteration']}: " + "; ".join(map(str, r["diverged"]))
    return None


def flatten(m: Any, prefix: str = "") -> dict[str, float | int | bool | None]:
    """Every number of a metrics dict under a dotted key (``wall.ratio``, ``iterations.25.mean_rms_error_m``,
    ``tp_vs_id_relative_rms_per_target.0``); strings are left out, None kept (a figure that has no value)."""
    out: dict[str, float | int | bool | None] = {}
    if isinstance(m, dict):
        for k, v in m.items():
            out |= flatten(v, f"{prefix}{k}.")
    elif isinstance(m, list):
        for i, v in enumerate(m):
            key = v["iteration"] if isinstance(v, dict) and "iteration" in v else i
            out |= flatten(
                {k: x for k, x in v.items() if k != "iteration"} if isinstance(v, dict) else v, f"{prefix}{key}."
            )
    else:
        x = m.item() if hasattr(m, "item") else m  # a numpy scalar
        if x is None or isinstance(x, bool | int | float):
            out[prefix[:-1]] = None if isinstance(x, float) and math.isnan(x) else x
    return out
