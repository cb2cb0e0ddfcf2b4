"""Property-based fuzzing of the REST API from its own OpenAPI schema (schemathesis, over ASGI).

Every operation gets a bounded number of generated requests, valid and invalid, checked with every
check schemathesis has (``--checks all``): none may be a server error (5xx), every response must
match the status codes, content types and schemas the OpenAPI document declares, a schema-valid
request must be accepted and an invalid one refused. The app runs in-process (no port, no network), with fast settings
(no viewer, no real-time pacing, one target); schemathesis starts and stops its lifespan.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import CHECKS as REGISTERED_CHECKS
from schemathesis.checks import load_all_checks
from support import SCRIPT, fast

from app.main import create_app

LIBRARY = Path(tempfile.mkdtemp(prefix="cmp-lab-fuzz-library-"))  # never the user's own library
# In-process requests name the host "testserver", and they come from a script (no Origin).
FUZZ = fast(n_targets=1, command_timeout=20.0, library=LIBRARY, allowed_hosts=("testserver",))
EXAMPLES = 40  # [-], per operation; the whole file stays well under a minute on 2 cores
load_all_checks()
# Every check schemathesis has (as `--checks all`): no 5xx; documented status codes, content types and
# bodies; schema-valid data accepted (2xx, or 404 for a target or name that does not exist); invalid
# data refused; 405 with an Allow header for undocumented methods; and the rest.
CHECKS = REGISTERED_CHECKS.get_all()
# Where validity depends on values in ways JSON Schema cannot say, a schema-valid body can still be
# refused with a 422 that says why: a wall through the arm's base or with a zero normal (PATCH
# /api/config), targets inside the base's singular region or beyond the reach annulus (PUT
# /api/targets), a path that does not move or lasts under 0.4 s (POST /api/demonstrations), DMP and
# TP parameters the library refuses (PUT /api/cmp, until the schema reads the cmp dataclasses'
# ranges), a center without its radius (GET /api/database), a target the database cannot predict
# (POST /api/generalise: too far outside the stored ones, or none stored). There, and only there,
# "schema-valid data is accepted" is not checked.
VALUE_RULES = {
    "PATCH /api/config",
    "PUT /api/targets",
    "POST /api/demonstrations",
    "PUT /api/cmp",
    "GET /api/database",
    "POST /api/generalise",
}
POSITIVE = next(c for c in CHECKS if getattr(c, "__name__", "") == "positive_data_acceptance")

app = create_app(FUZZ)
schema = schemathesis.openapi.from_asgi("/openapi.json", app).exclude(
    # The collision test runs three simulations and a gain search (seconds per call); its body is
    # validated by the same models as the rest and covered in tests/test_validation.py.
    path="/api/experiments/wall"
)


SENT: dict[int, int] = {}  # status code -> requests answered with it, over the whole module

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", autouse=True)
def remove_library_and_report(request):
    yield
    shutil.rmtree(LIBRARY, ignore_errors=True)
    capman = request.config.pluginmanager.getplugin("capturemanager")
    with capman.global_and_fixture_disabled():
        print(f"\n  fuzz: {sum(SENT.values())} requests, by status {dict(sorted(SENT.items()))}")


@schema.parametrize()
@settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=list(HealthCheck),
)
def test_no_server_errors_and_responses_match_the_schema(case):
    """Generated requests to every operation: never a 5xx, always a documented, schema-conforming reply."""
    response = case.call(timeout=30, headers=SCRIPT)
    SENT[response.status_code] = SENT.get(response.status_code, 0) + 1
    excluded = [POSITIVE] if case.operation.label in VALUE_RULES else []
    case.validate_response(response, checks=[c for c in CHECKS if c not in excluded])
