"""Where a sweep's runs execute: a local process pool (:func:`run_local`) or Ray (:func:`run_ray`),
the same rows either way. Each calls ``on_done(row, learned)`` in the parent as runs finish.

A worker process that dies (os._exit, SIGKILL, the OOM killer) is retried once, then recorded as
``crashed``. The local pool cannot tell which of the runs in flight killed it (all of them see
``BrokenProcessPool``), so every run in flight is retried once, alone: one that kills its worker
alone is the culprit. Ray retries a task whose worker died itself (``max_retries=1``).
"""

from __future__ import annotations

import multiprocessing
import os
import socket
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from typing import Any

from app.sweep.experiment import Experiment, reproduce, run_row
from app.sweep.grid import RunSpec, SweepError
from app.sweep.hook import LearnedCMPs
from app.sweep.threads import THREAD_ENV, one_thread
from app.sweep.version import code_version

OnDone = Callable[[dict[str, Any], LearnedCMPs | None], None]


def failed_row(spec: RunSpec, status: str, error: str) -> dict[str, Any]:
    """The row of a run that produced none itself."""
    return {
        "run_id": spec.run_id,
        **dict(spec.params),
        "status": status,
        "error": error,
        "warning": "",
        "seconds": None,
        "host": "",
        "code": code_version(),
    }


def run_local(
    specs: list[RunSpec], on_done: OnDone, workers: int, experiment: Experiment = reproduce, with_cmps: bool = False
) -> None:
    """Run ``specs`` on ``workers`` spawned processes, each with one BLAS thread."""
    context = multiprocessing.get_context("spawn")

    def pool() -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=one_thread)

    todo, alone = deque(specs), deque[RunSpec]()
    died_once: set[str] = set()
    executor = pool()
    running: dict[Future, RunSpec] = {}

    def submit(queue: deque[RunSpec]) -> None:
        spec = queue.popleft()
        try:
            future = executor.submit(run_row, spec, experiment, with_cmps)
        except BrokenProcessPool:  # it broke since the last wait: the run did not start
            queue.appendleft(spec)
            raise
        running[future] = spec

    try:
        while todo or alone or running:
            broke = False
            try:
                if alone:  # a run suspected of killing its worker runs with no other in flight
                    if not running:
                        submit(alone)
                else:
                    while todo and len(running) < workers:
                        submit(todo)
            except BrokenProcessPool:
                broke = True
            done: set[Future] = set()
            if running:
                done, _ = wait(running, return_when=FIRST_COMPLETED)
                if broke or any(isinstance(f.exception(), BrokenProcessPool) for f in done):
                    wait(running)  # the other runs in flight fail the same way (or had just finished)
                    done = set(running)
            died = []
            for f in done:
                spec = running.pop(f)
                exc = f.exception()
                if exc is None:
                    on_done(*f.result())
                elif isinstance(exc, BrokenProcessPool):
                    died.append(spec)
                else:  # not the run's own error (run_row catches those): e.g. a result that does not pickle
                    on_done(failed_row(spec, "error", f"{type(exc).__name__}: {exc}"), None)
            if died or broke:
                executor.shutdown(wait=True)
                executor = pool()
            for spec in died:
                if spec.run_id in died_once:
                    on_done(failed_row(spec, "crashed", "its worker process died, twice"), None)
                else:
                    died_once.add(spec.run_id)
                    alone.append(spec)
    except BaseException:  # Ctrl-C (or an error in on_done): stop the workers, keep what is recorded
        _stop(executor)
        raise
    executor.shutdown(wait=True)


def _stop(executor: ProcessPoolExecutor) -> None:
    """Cancel what has not started and end the workers now (they ignore SIGINT, see :mod:`.threads`)."""
    executor.shutdown(wait=False, cancel_futures=True)
    terminate = getattr(executor, "terminate_workers", None)  # Python 3.14
    if terminate is not None:
        terminate()
        return
    processes = dict(getattr(executor, "_processes", None) or {})
    for p in processes.values():
        p.terminate()
    for p in processes.values():
        p.join(timeout=5)


@contextmanager
def ray_session(address: str | None, workers: int | None) -> Iterator[Any]:
    """Ray, started locally (``address`` None, ``workers`` CPUs) or joined at ``address``
    (``auto``, ``host:port`` or ``ray://host:port``); one already initialised is used as it is.
    An address that cannot be reached is a :class:`SweepError` before any run."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        import ray
    except ImportError:
        raise SweepError("the ray backend needs Ray: pip install 'cmp-lab[ray]'") from None
    if address and address != "auto":
        check_reachable(address)
    if ray.is_initialized():
        yield ray
        return
    options: dict[str, Any] = {"log_to_driver": False, "runtime_env": {"env_vars": dict(THREAD_ENV)}}
    try:
        if address:
            ray.init(address=address, **options)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, **options)
    except Exception as exc:
        where = f"the Ray cluster at {address}" if address else "a local Ray instance"
        raise SweepError(
            f"cannot start or reach {where}: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
        ) from None
    try:
        yield ray
    finally:
        ray.shutdown()


def check_reachable(address: str, timeout: float = 3.0) -> None:
    """Fail fast (Ray itself retries for a minute) when nothing listens at ``host:port``."""
    hostport = address.split("://", 1)[-1]
    host, _, port = hostport.rpartition(":")
    if not host or not port.isdigit():
        raise SweepError(f"--address takes auto, host:port or ray://host:port, got {address!r}")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        raise SweepError(f"cannot reach the Ray cluster at {address}: {exc.strerror or exc}") from None


def run_ray(specs: list[RunSpec], on_done: OnDone, experiment: Experiment = reproduce, with_cmps: bool = False) -> None:
    """Run ``specs`` as Ray tasks of one CPU each (inside :func:`ray_session`)."""
    import ray
    from ray.exceptions import RayTaskError

    task = ray.remote(num_cpus=1, max_retries=1)(run_row)
    pending = {task.remote(spec, experiment, with_cmps): spec for spec in specs}
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                spec = pending.pop(ref)
                try:
                    row, learned = ray.get(ref)
                except RayTaskError as exc:
                    on_done(failed_row(spec, "error", str(exc).splitlines()[-1]), None)
                except ray.exceptions.RayError as exc:  # its worker (or node) died, and again on the retry
                    on_done(failed_row(spec, "crashed", f"{type(exc).__name__}: {str(exc).splitlines()[0]}"), None)
                else:
                    on_done(row, learned)
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
