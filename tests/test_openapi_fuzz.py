"""Property-based fuzzing of the REST API from its own OpenAPI schema (schemathesis, over ASGI).

Every operation gets a bounded number of generated requests, valid and invalid: none may be a
server error (5xx), and every response must match the status codes, content types and schemas
the OpenAPI document declares. The app runs in-process (no port, no network), with fast settings
(no viewer, no real-time pacing, one target); schemathesis starts and stops its lifespan.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import pytest
import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)
from support import fast

from app.main import create_app

LIBRARY = Path(tempfile.mkdtemp(prefix="cmp-lab-fuzz-library-"))  # never the user's own library
FUZZ = fast(n_targets=1, command_timeout=20.0, library=LIBRARY)
EXAMPLES = 40  # [-], per operation; the whole file stays well under a minute on 2 cores
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]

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
    response = case.call(timeout=30)
    SENT[response.status_code] = SENT.get(response.status_code, 0) + 1
    case.validate_response(response, checks=CHECKS)
