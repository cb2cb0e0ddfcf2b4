"""The engine thread's CPU priority: learning is throughput work, requests and the viewer latency work."""

from __future__ import annotations

import os
import sys
import threading


def lower_thread_priority(nice: int) -> None:
    """Make the calling thread ``nice`` steps less urgent for the OS scheduler (Linux only).

    Learning in fast pace is throughput work that takes all the CPU it gets; requests and the
    viewer are latency work. When the machine is busy, the scheduler then serves them first,
    and learning gets what is left. On Linux the niceness is per thread; elsewhere
    ``setpriority`` would slow the whole process, so nothing is done.
    """
    if nice <= 0 or not sys.platform.startswith("linux"):
        return
    tid = threading.get_native_id()
    try:
        os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + nice)
    except OSError:  # not permitted (a sandbox): run at the normal priority
        pass
