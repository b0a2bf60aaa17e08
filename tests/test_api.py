"""The REST API with the real app: health, token and control rules, every mission rule, live gains, recordings."""
import pytest

from sim.readers import read_recording

from server_fixtures import auth, client_for, control, make_state, wait_for


@pytest.fixture
def state(tmp_path):
    s = make_state(tmp_path)
    yield s
    s.session.stop()


@pytest.fixture
def client(state):
    with client_for(state) as c:
        yield c


def test_health_and_openapi(client):
    r = client.get("/health")
    assert r.status_code == 200 and r.json()["loop_running"] is True
    paths = client.get("/openapi.json").json()["paths"]
    for p in ("/health", "/api/missions", "/api/vehicle/arm", "/api/params", "/api/recordings", "/api/plan",
              "/api/dop/map", "/api/status"):
        assert p in paths


def test_health_503_before_the_loop_runs(tmp_path):
    s = make_state(tmp_path, start=False)
    with client_for(s) as c:
        assert c.get("/health").status_code == 503


def test_read_only_without_token(client):
    assert client.get("/api/missions").status_code == 200
    assert client.get("/api/params").status_code == 200
    assert client.get("/api/status").status_code == 200


@pytest.mark.parametrize("method, path, body", [
    ("post", "/api/vehicle/arm", {"mission": "scenario1"}), ("post", "/api/vehicle/takeoff", None),
    ("post", "/api/vehicle/land", None), ("post", "/api/vehicle/abort", None),
    ("patch", "/api/params", {"limits": {"vlimit": 0.4}}), ("post", "/api/missions", {"name": "x"}),
    ("post", "/api/params/presets/p1", None),
])
def test_actions_need_the_token(client, method, path, body):
    r = getattr(client, method)(path, json=body)
    assert r.status_code == 401 and "token" in r.json()["detail"]
    r = getattr(client, method)(path, json=body, headers={"Authorization": "Bearer wrong-token"})
    assert r.status_code == 403


def test_commands_need_the_control_lease(client):
    r = client.post("/api/vehicle/takeoff", headers=auth())
    assert r.status_code == 409 and "acquire" in r.json()["detail"]
    # Land and Abort never need it (tests/test_interlocks.py)
    assert client.post("/api/vehicle/land", headers=auth()).status_code == 200


def test_second_operator_is_refused(client):
    h = control(client, "alice")
    r = client.post("/api/control/acquire", json={"operator": "bob"}, headers=auth())
    assert r.status_code == 409 and "alice" in r.json()["detail"]
    r = client.post("/api/vehicle/guidance", json={"source": 0}, headers=auth("forged-lease"))
    assert r.status_code == 409
    assert client.post("/api/vehicle/guidance", json={"source": 0}, headers=h).status_code == 200
    client.post("/api/control/release", headers=h)
    assert client.post("/api/control/acquire", json={"operator": "bob"}, headers=auth()).status_code == 200


MISSION = {"name": "m1", "kind": "waypoints", "duration_s": 30,
           "waypoints": [{"x_m": 0.0, "y_m": 0.0, "height_m": 0.5, "heading_deg": 0, "wait_s": 2}]}


def with_wp(**kw):
    m = {**MISSION, "waypoints": [{**MISSION["waypoints"][0], **kw}]}
    return m


@pytest.mark.parametrize("mission, field, words", [
    (with_wp(x_m=3.0), ["waypoints", 0, "x_m"], "outside the flyable zone"),
    (with_wp(y_m=-2.0), ["waypoints", 0, "y_m"], "outside the flyable zone"),
    (with_wp(height_m=2.5), ["waypoints", 0, "height_m"], "outside the allowed height"),
    (with_wp(height_m=0.1), ["waypoints", 0, "height_m"], "outside the allowed height"),
    (with_wp(height_m=-1), ["waypoints", 0, "height_m"], "greater than 0"),
    (with_wp(heading_deg=175), ["waypoints", 0, "heading_deg"], "heading limit"),
    (with_wp(wait_s=-1), ["waypoints", 0, "wait_s"], "greater than or equal to 0"),
    ({**MISSION, "waypoints": []}, ["waypoints"], "at least 1"),
    ({k: v for k, v in MISSION.items() if k != "duration_s"}, ["duration_s"], "required"),
    ({**MISSION, "kind": "teleport"}, ["kind"], "not one of"),
    ({**MISSION, "name": "../../etc"}, ["name"], "letters, digits"),
    ({**MISSION, "colour": "red"}, ["colour"], "Extra inputs"),
])
def test_every_mission_rule_is_a_422_naming_the_field(client, mission, field, words):
    r = client.post("/api/missions", json=mission, headers=auth())
    assert r.status_code == 422, r.text
    errs = r.json()["detail"]
    hit = [e for e in errs if e["loc"][-len(field):] == field]
    assert hit and words in hit[0]["msg"], errs


def test_mission_upload_yaml_and_list(client):
    text = "name: yaml_one\nkind: waypoints\nduration_s: 20\nwaypoints:\n  - {x_m: 0.5, y_m: 0, height_m: 0.8}\n"
    r = client.post("/api/missions", content=text, headers={**auth(), "Content-Type": "application/yaml"})
    assert r.status_code == 201
    assert "yaml_one" in [m["name"] for m in client.get("/api/missions").json()]
    assert client.get("/api/missions/yaml_one").json()["waypoints"][0]["x_m"] == 0.5
    r = client.post("/api/missions", content="name: [oops", headers={**auth(), "Content-Type": "application/yaml"})
    assert r.status_code == 422 and "not valid YAML" in r.json()["detail"][0]["msg"]


def test_gain_change_applied_at_next_tick_or_rejected_whole(client, state):
    h = control(client)
    r = client.patch("/api/params", json={"limits": {"vlimit": 0.45}}, headers=h)
    assert r.status_code == 200 and r.json()["limits"]["vlimit"] == 0.45
    from sim.control import gains as G
    assert state.session.vehicle.g[G.G_VLIMIT] == 0.45          # in the array the loop reads
    before = state.session.vehicle.g
    r = client.patch("/api/params", json={"limits": {"vlimit": 0.5, "tlimit": -1}}, headers=h)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["limits", "tlimit"]
    assert state.session.vehicle.g is before                    # nothing of the rejected patch applied
    assert client.get("/api/params").json()["limits"]["vlimit"] == 0.45


def test_presets_save_and_load(client):
    h = control(client)
    client.patch("/api/params", json={"heading": {"kp": 0.04}}, headers=h)
    assert client.post("/api/params/presets/fast_yaw", headers=h).status_code == 201
    client.patch("/api/params", json={"heading": {"kp": 0.02}}, headers=h)
    r = client.post("/api/params/presets/fast_yaw/load", headers=h)
    assert r.status_code == 200 and r.json()["heading"]["kp"] == 0.04
    assert client.post("/api/params/presets/nosuch/load", headers=h).status_code == 404
    assert "fast_yaw" in client.get("/api/params/presets").json()


def test_unknown_recording_and_traversal_are_404(client):
    assert client.get("/api/recordings/nosuch.csv", headers=auth()).status_code == 404
    assert client.get("/api/recordings/..%2F..%2Fetc%2Fpasswd", headers=auth()).status_code == 404


def test_arm_unknown_mission(client):
    h = control(client)
    r = client.post("/api/vehicle/arm", json={"mission": "nosuch"}, headers=h)
    assert r.status_code == 404


def test_takeoff_is_refused_with_words_when_not_armed(client, state):
    h = control(client)
    r = client.post("/api/vehicle/takeoff", headers=h)
    assert r.status_code == 409 and "no mission armed" in r.json()["detail"]
    assert client.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h).status_code == 200
    # an arm refused after a good one: the operator meant that mission, so nothing is armed
    assert client.post("/api/vehicle/arm", json={"mission": "nosuch"}, headers=h).status_code == 404
    r = client.post("/api/vehicle/takeoff", headers=h)
    assert r.status_code == 409 and "the last arm was refused (404: mission 'nosuch'" in r.json()["detail"]
    assert (client.get("/api/status").json()["telemetry"] or {}).get("throttle_stick", 0.0) == 0.0
    assert client.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h).status_code == 200
    assert client.post("/api/vehicle/takeoff", headers=h).status_code == 200
    # a flight that has ended is not armed either
    assert client.post("/api/vehicle/abort", headers=h).status_code == 200
    wait_for(lambda: client.get("/api/status").json()["telemetry"]["fsm_state"] == 7)
    r = client.post("/api/vehicle/takeoff", headers=h)
    assert r.status_code == 409 and "the last flight has ended (aborted)" in r.json()["detail"]


@pytest.mark.slow
def test_fly_scenario1_over_the_api_and_download_the_recording(tmp_path):
    # 50 times real time: the flight takes about a second, and the recording stays the size of the flight
    # (a loop running as fast as it can would write millions of hover rows while the test waits)
    s = make_state(tmp_path, speed=50.0)
    try:
        with client_for(s) as c:
            h = control(c)
            r = c.post("/api/vehicle/arm", json={"mission": "scenario1"}, headers=h)
            assert r.status_code == 200
            name = r.json()["recording"]
            assert c.post("/api/vehicle/takeoff", headers=h).status_code == 200
            # the station lands a finished mission itself (interlocks.land_at_mission_end)
            wait_for(lambda: (c.get("/api/status").json()["telemetry"] or {}).get("wp_index") == 2 and
                     c.get("/api/status").json()["telemetry"]["fsm_state"] in (4, 5, 6), timeout=120)
            # the file reads while it is being written (synced every second)
            wait_for(lambda: len(read_recording(tmp_path / "recordings" / name)) > 100)
            assert c.post("/api/vehicle/land", headers=h).status_code == 200
            wait_for(lambda: c.get("/api/status").json()["telemetry"]["fsm_state"] == 6, timeout=120)
            wait_for(lambda: not any(x["recording_now"] for x in c.get("/api/recordings").json()), timeout=60)
            r = c.get(f"/api/recordings/{name}", headers=h)
            # recorded compressed as it flies (backend/recorder.py)
            assert name.endswith(".csv.gz")
            assert r.status_code == 200 and r.headers["content-type"].startswith("application/gzip")
            (tmp_path / "dl.csv.gz").write_bytes(r.content)
            rec = read_recording(tmp_path / "dl.csv.gz")
            assert rec.meta["mission"] == "scenario1"
            assert rec["fsm_state"].max() == 6 and abs(rec["true_x"][rec["fsm_state"] == 4][-1] + 1.0) < 0.1
            assert c.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h).status_code == 200
    finally:
        s.session.stop()


def test_telemetry_websocket(client):
    with client.websocket_connect("/ws/telemetry") as ws:
        a = ws.receive_json()
        b = ws.receive_json()
    assert {"t", "fsm_state_name", "true_x", "pwm1", "battery_v", "link"} <= set(a)
    assert b["t"] >= a["t"]


def test_planner_preview_and_dop_map(client):
    import yaml
    from sim.mission import MISSION_DIR
    m = yaml.safe_load((MISSION_DIR / "idvd_obstacle.yaml").read_text())
    assert client.post("/api/plan", json=m).status_code == 401
    r = client.post("/api/plan", json=m, headers=auth())
    assert r.status_code == 200 and r.json()["report"]["feasible"] is True and len(r.json()["paths"][0]) > 10
    r = client.get("/api/dop/map", params={"height_m": 1.2, "n": 11})
    assert r.status_code == 200 and 0 < r.json()["stats"]["tracked_fraction"] <= 1
    assert client.get("/api/dop/map", params={"height_m": 9}).status_code == 422


@pytest.mark.slow
def test_fly_the_idvd_mission_over_the_api(tmp_path):
    """Arm the thesis' IDVD mission: planned at arm time, take-off and hover at the start, then the
    reference is fed every tick; the vehicle goes around the obstacle (safe radius 0.8 m) to the goal."""
    import numpy as np
    s = make_state(tmp_path, realtime=False)
    try:
        with client_for(s) as c:
            h = control(c)
            r = c.post("/api/vehicle/arm", json={"mission": "idvd_obstacle"}, headers=h)
            assert r.status_code == 200, r.text
            assert r.json()["plan"]["feasible"] is True
            name = r.json()["recording"]
            c.post("/api/vehicle/takeoff", headers=h)
            wait_for(lambda: s.session.feeder.t_start is not None, timeout=120)
            # a finished plan lands by itself (interlocks: mission_end_hover_s at the goal, then land)
            wait_for(lambda: c.get("/api/status").json()["telemetry"]["fsm_state"] == 6, timeout=240)
            assert c.get("/api/status").json()["telemetry"]["land_reason_name"] == "mission_end"
            # the recording is complete once its writer has written the last rows
            wait_for(lambda: name not in s.session.recordings_being_written(), timeout=240)
        rec = read_recording(tmp_path / "recordings" / name)
        follow = rec["guidance"] == 1
        assert follow.sum() > 30 / 0.005
        r_xy = np.hypot(rec["true_x"][follow], rec["true_y"][follow])
        assert r_xy.min() > 0.7                     # 0.4 m obstacle + 0.3 m vehicle radius: never touched
        end = follow & (rec["fsm_state"] <= 4)
        assert abs(rec["true_x"][end][-1] - 1.5) < 0.1 and abs(rec["true_z"][end][-1] - 1.0) < 0.1
    finally:
        s.session.stop()
