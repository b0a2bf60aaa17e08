"""The OpenAPI document says what the server accepts (issue 21): five requests the schema called valid got 422.
Each is now either accepted, or refused by the schema itself (checked here with the document's own JSON schema)."""
import pytest
import yaml

from server_fixtures import auth, client_for, control, make_state


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    s = make_state(tmp_path_factory.mktemp("schema"))
    with client_for(s) as c:
        yield c
    s.session.stop()


def _body_schema(client, path, method, ctype="application/json"):
    op = client.get("/openapi.json").json()["paths"][path][method]
    return op["requestBody"], op["requestBody"]["content"][ctype]["schema"]


jsonschema_rs = pytest.importorskip("jsonschema_rs")     # schemathesis' own validator (the test extra)


def _valid(schema, doc) -> bool:
    return jsonschema_rs.validator_for(schema).is_valid(doc)


def test_extra_keys_in_a_gains_patch_are_invalid_by_the_schema(client):
    _, schema = _body_schema(client, "/api/params", "patch")
    assert _valid(schema, {"position": {"kp": 0.8}})
    assert not _valid(schema, {"position": {"kp": 0.8}, "nosuch": 1})
    assert not _valid(schema, {"position": {"kp": 0.8, "nosuch": 1}})
    r = client.patch("/api/params", json={"position": {"kp": 0.8}, "nosuch": 1}, headers=control(client))
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["nosuch"]


def test_an_empty_diagnose_body_or_yaml_mission_is_invalid_by_the_schema(client):
    body, schema = _body_schema(client, "/api/diagnose", "post", "text/csv")
    assert body["required"] and not _valid(schema, "") and not _valid(schema, "  \n")
    _, schema = _body_schema(client, "/api/missions", "post", "application/yaml")
    assert not _valid(schema, "") and _valid(schema, "name: x\n")
    r = client.post("/api/missions", content=b"", headers={**auth(), "content-type": "application/yaml"})
    assert r.status_code == 422 and "empty body" in r.text


def test_an_empty_object_is_not_a_plan_file_by_the_schema(client):
    _, schema = _body_schema(client, "/api/missions/import-plan", "post")
    assert not _valid(schema, {})
    plan = {"fileType": "Plan", "mission": {"items": [
        {"type": "SimpleItem", "command": 16, "frame": 1, "params": [2, 0, 0, None, 0.5, 0.0, -0.8]}]}}
    assert _valid(schema, plan)
    r = client.post("/api/missions/import-plan", params={"name": "from_qgc"}, json=plan, headers=auth())
    assert r.status_code == 201, r.text


@pytest.mark.slow
def test_the_plan_routes_own_example_is_planned(client):
    body, schema = _body_schema(client, "/api/plan", "post")
    example = body["content"]["application/json"]["example"]
    assert _valid(schema, example) and example["kind"] == "idvd"
    assert not _valid(schema, {"name": "square", "kind": "waypoints"})       # the planner takes IDVD only
    r = client.post("/api/plan", json=example, headers=auth())
    assert r.status_code == 200, r.text[:500]
    assert yaml.safe_dump(example)                                            # a plain document
