"""The console's day: disarm on the ground, control released by its holder and by a closing page's beacon,
the station's message log (who did what, every vehicle's) and the last minutes of telemetry a reload restores."""
import json

import pytest

from server_fixtures import TOKEN, auth, client_for, control, make_state, wait_for


@pytest.fixture
def app(tmp_path):
    state = make_state(tmp_path, speed=8.0)
    state.watcher.start()
    c = client_for(state)
    yield state, c
    state.watcher.stop()
    state.session.stop()


def texts(c, after=0):
    return [e["text"] for e in c.get("/api/events", params={"after": after}).json()["events"]]


def test_an_armed_vehicle_on_the_ground_disarms(app):
    state, c = app
    h = control(c, "ann")
    rec = c.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h).json()["recording"]
    assert rec in state.active_recordings()
    # Disarm needs the token (never the lease, like Land)
    assert c.post("/api/vehicle/disarm").status_code == 401
    r = c.post("/api/vehicle/disarm", headers=auth())
    assert r.status_code == 200 and r.json() == {"disarmed": True, "recording": rec}
    st = c.get("/api/status").json()
    assert st["mission"] is None and st["recording"] is None
    wait_for(lambda: rec not in state.active_recordings())
    # nothing armed: take off is refused until the next Arm
    assert c.post("/api/vehicle/takeoff", headers=h).status_code == 409
    assert any(t.startswith("qb1: disarmed") for t in texts(c))


@pytest.mark.slow
def test_land_on_the_ground_disarms_and_in_the_air_lands(app):
    state, c = app
    h = control(c, "ann")
    c.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h)
    r = c.post("/api/vehicle/land", headers={**auth(), "X-Operator": "bob"})
    assert r.json()["disarmed"] is True and c.get("/api/status").json()["mission"] is None
    events = c.get("/api/events").json()["events"]
    assert events[-1]["operator"] == "bob" and "disarmed on the ground" in events[-1]["text"]
    # flying: Land lands (never refused), and Disarm is refused with the reason
    c.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h)
    c.post("/api/vehicle/takeoff", headers=h)
    wait_for(lambda: (c.get("/api/status").json()["telemetry"] or {}).get("fsm_state_name") in
             ("go_to_waypoint", "hover_at_waypoint", "continuous_hover"), timeout=120)
    r = c.post("/api/vehicle/disarm", headers=auth())
    assert r.status_code == 409 and "Land" in r.json()["detail"]
    r = c.post("/api/vehicle/land", headers={**auth(), "X-Operator": "carol"})
    assert r.status_code == 200 and r.json()["disarmed"] is False
    wait_for(lambda: c.get("/api/status").json()["telemetry"]["fsm_state_name"] == "landed", timeout=120)
    # the landing is in the log, with who asked and what the vehicle did
    wait_for(lambda: any(t.startswith("qb1: landed") for t in texts(c)))
    events = c.get("/api/events").json()["events"]
    assert {"operator": "carol", "text": "qb1: land"}.items() <= next(e for e in events if e["text"] == "qb1: land").items()
    assert any(e["text"] == "qb1: landed (a land command)" and e["operator"] is None for e in events)
    # the ring kept the flight: a reloaded console gets its charts and its ground track back
    rec = c.get("/api/telemetry/recent", params={"seconds": 300}).json()
    assert rec["rate_hz"] == state.settings.console.history_rate_hz
    assert len(rec["t"]) == len(rec["mocap_x"]) == len(rec["recording"]) > 10
    assert max(z for z in rec["mocap_z"] if z is not None) > 0.3          # it flew
    assert all(t is not None for t in rec["t"])


def test_release_by_the_holder_and_by_a_closing_pages_beacon(app):
    state, c = app
    r = c.post("/api/control/acquire", json={"operator": "ann"}, headers=auth()).json()
    # a new tab of the same operator cannot take it while it is held...
    assert c.post("/api/control/acquire", json={"operator": "ann"}, headers=auth()).status_code == 409
    # ...the beacon needs the token and the lease in its body (sendBeacon sends no headers)
    beacon = lambda body: c.post("/api/control/release-beacon", content=body,
                                 headers={"Content-Type": "text/plain;charset=UTF-8"})
    assert beacon(json.dumps({"lease": r["lease"]})).status_code == 401
    assert beacon(json.dumps({"token": "wrong-token-x", "lease": r["lease"]})).status_code == 403
    assert beacon("not json").status_code == 401 and beacon("x" * 5000).status_code == 413
    assert beacon(json.dumps({"token": TOKEN, "lease": "someone-elses"})).json() == {"released": False}
    assert state.authority.holder()["operator"] == "ann"
    assert beacon(json.dumps({"token": TOKEN, "lease": r["lease"]})).json() == {"released": True}
    assert state.authority.holder() is None
    # the same operator in a new tab takes it back with the token, and releases it with the button's route
    again = c.post("/api/control/acquire", json={"operator": "ann"}, headers=auth()).json()
    assert c.post("/api/control/release", headers=auth(again["lease"])).json() == {"released": True}
    t = texts(c)
    assert t.count("ann took control") == 2 and "ann released control (the console's page closed)" in t
    assert "ann released control" in t
