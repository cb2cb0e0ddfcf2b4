"""A short load run (the small version of benchmarks/bench_load.py): 8 REST clients for ~8 s while
learning runs, over a real socket. Zero errors and learning still progressing; latency is reported,
never asserted (it depends on the machine)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from support import fast

from app.background import BackgroundServer
from app.main import create_app

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from benchmarks.bench_load import run_load  # noqa: E402

CLIENTS = 8  # [-]
DURATION = 8.0  # [s]

pytestmark = pytest.mark.slow


def test_concurrent_clients_get_no_errors_and_learning_progresses(tmp_path, capsys):
    """8 clients polling state/history and sending commands for 8 s: 0 errors, >100 requests, iterations grow."""
    settings = fast(library=tmp_path / "lib")
    with BackgroundServer(create_app(settings)) as url:
        report = run_load(url, clients=CLIENTS, duration=DURATION)
    with capsys.disabled():
        print("\n" + "\n".join("  load: " + line for line in report.lines()))
    assert report.errors == []
    assert report.served > 100
    assert {"state", "history", "config", "invalid"} <= {k for k, v in report.latencies.items() if v}
    assert report.iterations[1] > report.iterations[0] and report.statuses[1] == "learning"
