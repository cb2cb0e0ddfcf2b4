"""One BLAS/OpenMP thread per sweep worker, set before numpy loads there.

This module imports nothing but the standard library, so that a spawned worker can run
:func:`one_thread` as its initializer before anything imports numpy (a pool of W workers on W
cores, each with a multi-threaded BLAS, would oversubscribe the cores; and a run's floating-point
sums must not depend on how many threads computed them).
"""

from __future__ import annotations

import os
import signal
import sys

THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "BLIS_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}

numpy_loaded_before = False
"""Whether numpy was already imported when :func:`one_thread` ran (then its BLAS kept its threads)."""


def one_thread() -> None:
    """A local pool worker's initializer: one thread per library, and Ctrl-C left to the parent
    (which stops the workers itself, so that none prints a traceback)."""
    global numpy_loaded_before
    numpy_loaded_before = "numpy" in sys.modules
    os.environ.update(THREAD_ENV)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
