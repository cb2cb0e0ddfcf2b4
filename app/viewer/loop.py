"""viser's event loop as the one thread that changes the viewer.

viser 1.1.1 queues every outgoing message through ``AsyncMessageBuffer.push``
(``viser/infra/_async_message_buffer.py``), which calls ``self.message_event.set()`` on an
``asyncio.Event`` from whatever thread pushes. ``Event.set`` iterates the event's waiters, a deque
holding one future per connected tab's producer task, while the event loop appends and removes
those futures as the tasks wait and wake. A push from any other thread (our render thread, viser's
callback pool, the engine thread's reply callbacks) therefore races the loop; with a few tabs open
and a short GIL switch interval it surfaces as ``RuntimeError: deque mutated during iteration``.

So every scene and GUI mutation of the lab runs on viser's own loop: the render loop is a task
there, widget and drag callbacks are ``async`` (viser awaits them there), and other threads hand
their updates over with :meth:`ViewerLoop.post`. Blocking work (engine calls that wait, file I/O,
the collision test) runs on a small worker pool and returns its result to the loop.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Coroutine
from concurrent.futures import ThreadPoolExecutor
from typing import Any, TypeVar

import viser

T = TypeVar("T")


class ViewerLoop:
    """Run viewer updates on viser's event loop, and blocking work beside it."""

    def __init__(self, server: viser.ViserServer, workers: int = 2):
        self.loop = server.get_event_loop()
        self._pool = ThreadPoolExecutor(workers, thread_name_prefix="cmp-viewer-work")

    def on_loop(self) -> bool:
        """True in the loop's own thread (inside its callbacks and tasks)."""
        try:
            return asyncio.get_running_loop() is self.loop
        except RuntimeError:
            return False

    def post(self, fn: Callable[..., Any], *args: Any) -> None:
        """Call ``fn(*args)`` on the loop: at once from the loop itself, else as soon as it is free."""
        if self.on_loop():
            fn(*args)
            return
        try:
            self.loop.call_soon_threadsafe(fn, *args)
        except RuntimeError:  # loop closed: the server has stopped and nobody is watching
            pass

    def run(self, coro: Coroutine[Any, Any, T], timeout: float = 60.0) -> T:
        """Run a coroutine on the loop from another thread and wait for its result."""
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    async def blocking(self, fn: Callable[..., T], *args: Any) -> T:
        """``fn(*args)`` on a worker thread, awaited from the loop; fn must not touch viser."""
        return await self.loop.run_in_executor(self._pool, fn, *args)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
