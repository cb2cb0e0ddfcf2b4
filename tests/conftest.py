"""Fixtures shared by the test files: the paper's arm and its start posture, a running engine and
a REST client of a fast lab (see ``support.FAST``). Helpers that are not fixtures (``poll``,
``wait_for``, ``fast``, the browser tab) are in support.py.

Markers (registered in pyproject.toml): ``slow`` for tests of several seconds (subprocesses,
load, fuzzing, the reproduction), ``browser`` for headless Chromium. The quick tier is
``python -m pytest -m "not slow and not browser"``.
"""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest
from support import CHROMIUM, DATA, FAST, FLAGS, SEED, Y0, lab_client, require_chromium

from app.engine.engine import Engine
from app.main import create_app
from cmp.arm import ArmParams, PlanarArm


@pytest.fixture(scope="module")
def arm() -> PlanarArm:
    """The paper's three-link planar arm (1 m, 1 kg links, no gravity)."""
    return PlanarArm(ArmParams())


@pytest.fixture(scope="module")
def q0(arm) -> np.ndarray:
    """The arm's posture with the end effector at Y0 [rad], (3,)."""
    return arm.inverse_kinematics(np.array(Y0), np.array(SEED))


@pytest.fixture
def engine():
    """A started engine of the fast lab; stopped (thread joined) after the test."""
    e = Engine(FAST)
    e.start()
    yield e
    e.stop()


@pytest.fixture
def client():
    """A TestClient of the fast lab, inside its lifespan (engine running)."""
    with lab_client(create_app(FAST)) as c:
        yield c


@pytest.fixture(scope="module")
def browser():
    """Headless Chromium with the flags of ../shared/BROWSER.md, one for the module (a module may
    define its own, as the tab and site-guard tests do)."""
    require_chromium()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        yield b
        b.close()


def pytest_sessionfinish(session, exitstatus):
    """The run's lab data (support.DATA: libraries, CMP databases) goes with the run."""
    shutil.rmtree(DATA, ignore_errors=True)


@pytest.fixture(scope="session")
def ray_instance():
    """A local Ray instance of 2 CPUs for the whole test run: its start-up (seconds) is paid once;
    ``cmp-lab sweep --backend ray`` uses an initialised Ray as it is. Dashboard and usage stats off."""
    if os.environ.get("CI") == "true":
        import ray  # CI installs the ray extra (./dev): missing, it is a failure
    else:
        ray = pytest.importorskip("ray")
    from app.sweep.threads import THREAD_ENV

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": dict(THREAD_ENV)})
    yield ray
    ray.shutdown()
