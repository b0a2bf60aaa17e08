"""Property-based fuzz of the OpenAPI document (schemathesis): no 5xx, and every answer as documented.

Bounded: a few examples per operation, no deadline; runs with the operator's token and lease so the
protected operations are reached too.
"""
import atexit
import importlib.util
import shutil
import tempfile
from pathlib import Path

import pytest

if importlib.util.find_spec("schemathesis") is None:
    pytest.skip("schemathesis not installed", allow_module_level=True)
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from fastapi.testclient import TestClient  # noqa: E402

from backend.app import create_app  # noqa: E402
from server_fixtures import auth, make_state  # noqa: E402

pytestmark = pytest.mark.slow       # schemathesis over the whole OpenAPI

_dir = Path(tempfile.mkdtemp(prefix="qball-fuzz-"))
atexit.register(shutil.rmtree, _dir, ignore_errors=True)
STATE = make_state(_dir, start=False)       # its loop starts with the module's tests, not when pytest collects it
APP = create_app(STATE)
FUZZ_TIMEOUT_S = 120.0       # a request's read timeout (a hung server fails; a slow, loaded one does not)
RULES_BEYOND_SCHEMA = {("POST", "/api/missions"), ("POST", "/api/plan"), ("POST", "/api/vehicle/arm"),
                       ("POST", "/api/missions/import-plan"),     # a .plan's items must map to the lab's frame
                       ("PATCH", "/api/params")}                  # gain limits scale with the vehicle, margins


@pytest.fixture(scope="module")
def headers():
    """The operator's token and lease, on a running station (stopped after the module)."""
    STATE.session.start()
    try:
        assert STATE.session.running.wait(60), STATE.session.error
        with TestClient(APP) as c:
            lease = c.post("/api/control/acquire", json={"operator": "fuzz"}, headers=auth()).json()["lease"]
        yield auth(lease)
    finally:
        STATE.session.stop()
# One pytest parameter per documented operation, named by it ("GET /health"): the names come from the app's own
# OpenAPI document, schemathesis (about 1.5 s to import and load the schema) only when the module's tests run.
# Not `@schema.parametrize()`: its items all share one node id ("test_no_server_errors"), and pytest-xdist, which
# hands out tests by node id, then ran one of the 50.
DOCUMENTED = [f"{method.upper()} {path}" for path, methods in APP.openapi()["paths"].items() for method in methods]


@pytest.fixture(scope="module")
def operations():
    import schemathesis

    schema = schemathesis.openapi.from_asgi("/openapi.json", APP)
    return [result.ok() for result in schema.get_all_operations()]


def test_every_operation_of_the_api_is_fuzzed_under_a_name_of_its_own(operations):
    labels = [op.label for op in operations]
    assert len(set(labels)) == len(labels) == len(DOCUMENTED) and set(labels) == set(DOCUMENTED)


@pytest.mark.parametrize("label", DOCUMENTED)
@settings(max_examples=12, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(data=st.data())
def test_no_server_errors(label, data, headers, operations):
    from schemathesis.checks import positive_data_acceptance

    operation = next(op for op in operations if op.label == label)
    case = data.draw(operation.as_strategy())
    # Every check, schema conformance included.  Positive data acceptance is left out where a body that
    # fits the JSON schema may still break a rule the schema cannot say (the lab's flyable zone, the
    # plan being feasible, a stored mission existing and being flyable): there 422 is the right answer.
    excluded = [positive_data_acceptance] if (case.method, case.path) in RULES_BEYOND_SCHEMA else []
    # what is checked is the answer, not how fast it comes: schemathesis' own 10 s read timeout failed a planner
    # request once on a machine at load 10 (FUZZ_TIMEOUT_S bounds a hung request instead)
    case.call_and_validate(headers=headers, excluded_checks=excluded, timeout=FUZZ_TIMEOUT_S)
