"""Property-based fuzz of the OpenAPI document (schemathesis): no request makes the server answer 5xx.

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
from fastapi.testclient import TestClient  # noqa: E402

from backend.app import create_app  # noqa: E402
from server_fixtures import auth, make_state  # noqa: E402

_dir = Path(tempfile.mkdtemp(prefix="qball-fuzz-"))
STATE = make_state(_dir)
APP = create_app(STATE)
with TestClient(APP) as _c:
    LEASE = _c.post("/api/control/acquire", json={"operator": "fuzz"}, headers=auth()).json()["lease"]
HEADERS = auth(LEASE)


def _cleanup():
    STATE.session.stop()
    shutil.rmtree(_dir, ignore_errors=True)


atexit.register(_cleanup)
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@schema.parametrize()
@settings(max_examples=12, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
def test_no_server_errors(case):
    response = case.call(headers=HEADERS)
    assert response.status_code < 500, (case.method, case.formatted_path, response.status_code, response.text[:300])
