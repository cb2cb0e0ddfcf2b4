"""Experiments for the sweep's fault tests (not a test module): importable by a spawned worker,
which gets the test process's sys.path. Each behaves as the reproduce experiment except on the
run whose kp is :data:`BAD_KP`."""

from __future__ import annotations

import os

from app.sweep.experiment import reproduce

BAD_KP = 77.0


def raises(spec, with_cmps):
    """The reproduce experiment, which raises on kp = BAD_KP."""
    if dict(spec.params).get("kp") == BAD_KP:
        raise RuntimeError("a run that raises")
    return reproduce(spec, with_cmps)


def kills_its_worker(spec, with_cmps):
    """The reproduce experiment, whose worker process dies on kp = BAD_KP (as under SIGKILL)."""
    if dict(spec.params).get("kp") == BAD_KP:
        os._exit(9)
    return reproduce(spec, with_cmps)


def threads(spec, with_cmps):
    """What a worker's environment is: its BLAS/OpenMP thread count and whether numpy came first."""
    from app.sweep import threads as t

    return {"omp_threads": int(os.environ["OMP_NUM_THREADS"]), "numpy_before": t.numpy_loaded_before}, None
