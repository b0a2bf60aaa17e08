"""Property-based fuzz of the OpenAPI document (schemathesis): no 5xx, and every answer as documented.

Bounded: a few examples per operation, no deadline; runs with the operator's token and lease so the
protected operations are reached too.
"""
import atexit
import shutil
import tempfile
from pathlib import Path

import pytest

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, settings  # noqa: E402
from schemathesis.checks import positive_data_acceptance  # noqa: E402
from fastapi.testclient import TestClient  # noqa: E402

from backend.app import create_app  # noqa: E402
from server_fixtures import auth, make_state  # noqa: E402

pytestmark = pytest.mark.slow       # schemathesis over the whole OpenAPI

_dir = Path(tempfile.mkdtemp(prefix="qball-fuzz-"))
STATE = make_state(_dir)
APP = create_app(STATE)
with TestClient(APP) as _c:
    LEASE = _c.post("/api/control/acquire", json={"operator": "fuzz"}, headers=auth()).json()["lease"]
HEADERS = auth(LEASE)
RULES_BEYOND_SCHEMA = {("POST", "/api/missions"), ("POST", "/api/plan"), ("POST", "/api/vehicle/arm"),
                       ("POST", "/api/missions/import-plan"),     # a .plan's items must map to the lab's frame
                       ("PATCH", "/api/params")}                  # gain limits scale with the vehicle, margins


def _cleanup():
    STATE.session.stop()
    shutil.rmtree(_dir, ignore_errors=True)


atexit.register(_cleanup)
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@schema.parametrize()
@settings(max_examples=12, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
def test_no_server_errors(case):
    # Every check, schema conformance included.  Positive data acceptance is left out where a body that
    # fits the JSON schema may still break a rule the schema cannot say (the lab's flyable zone, the
    # plan being feasible, a stored mission existing and being flyable): there 422 is the right answer.
    excluded = [positive_data_acceptance] if (case.method, case.path) in RULES_BEYOND_SCHEMA else []
    case.call_and_validate(headers=HEADERS, excluded_checks=excluded)
