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


def quick_or_dies_after_another(spec, with_cmps):
    """No experiment, only its parameters as figures. kp = BAD_KP waits until another run has
    returned (the file $SWEEP_TEST_MARKER exists) and kills its worker at once: the sweep is then
    busy recording that other run, and its next submit meets the broken pool."""
    import time
    from pathlib import Path

    marker = Path(os.environ["SWEEP_TEST_MARKER"])
    kp = dict(spec.params)["kp"]
    if kp == BAD_KP:
        deadline = time.monotonic() + 30
        while not marker.exists() and time.monotonic() < deadline:
            time.sleep(0.001)
        os._exit(9)
    marker.touch()
    return {"kp_seen": kp}, None
