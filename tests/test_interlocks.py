"""Every interlock of backend/interlocks.py at the API (and CLI) level."""
from __future__ import annotations

import copy

import pytest
import yaml

from backend.cli import main
from sim.guidance import waypoints as W
from sim.mission import MISSION_DIR
from server_fixtures import auth, client_for, control, make_state


@pytest.fixture(scope="module")
def state(tmp_path_factory):
    s = make_state(tmp_path_factory.mktemp("interlocks"), realtime=False, start=False)
    yield s
    s.session.stop()


@pytest.fixture()
def client(state):
    with client_for(state) as c:
        yield c


def _fly(state, waypoints, land_at_end=False):
    """Arm and lift off at once, ticking the loop by hand (no thread): the state machine's own clock."""
    s = state.session
    s.arm("test", waypoints, land_at_end=land_at_end)
    s.vehicle.set_input("throttle", 0.6)
    for _ in range(20000):
        s.tick_once()
        if s.vehicle.state in (W.ST_HOVER, W.ST_CONT_HOVER):
            return
    raise AssertionError("did not reach hover")


# ---------------------------------------------------------------- land and abort, the lease
def test_land_and_abort_need_only_the_token(client, state):
    other = control(client, "bob")                     # somebody else holds the lease
    for cmd in ("land", "abort"):
        assert client.post(f"/api/vehicle/{cmd}").status_code == 401
        assert client.post(f"/api/vehicle/{cmd}", headers={"Authorization": "Bearer wrong-token"}).status_code == 403
        r = client.post(f"/api/vehicle/{cmd}", headers=auth())
        assert r.status_code == 200, r.text
    # the rest still needs the lease
    assert client.post("/api/vehicle/takeoff", headers=auth()).status_code == 409
    client.post("/api/control/release", headers=other)


def test_heartbeat_keeps_the_lease_and_says_when_it_is_lost(client, state):
    now = [1000.0]
    auth_ = state.authority
    old_clock = auth_.clock
    auth_.clock = lambda: now[0]
    try:
        h = control(client, "alice")
        for _ in range(5):                     # five lease periods, renewed by the heartbeat alone
            now[0] += 0.9 * auth_.lease_s
            r = client.post("/api/control/heartbeat", headers=h)
            assert r.status_code == 200, r.text
        assert client.get("/api/status").json()["control"]["operator"] == "alice"
        now[0] += 1.1 * auth_.lease_s
        r = client.post("/api/control/heartbeat", headers=h)
        assert r.status_code == 409 and "acquire" in r.json()["detail"]
        # a heartbeat never hands out a lease; the lapsed lease does not come back
        assert client.get("/api/status").json()["control"] is None
        assert client.post("/api/control/heartbeat", headers=auth()).status_code == 409
        # Land is still accepted without any lease
        assert client.post("/api/vehicle/land", headers=auth()).status_code == 200
    finally:
        auth_.clock = old_clock


# ---------------------------------------------------------------- guidance
def test_trajectory_guidance_without_a_reference_is_refused(client, state):
    h = control(client, "carol")
    try:
        r = client.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h)
        assert r.status_code == 200, r.text
        r = client.post("/api/vehicle/guidance", json={"source": 1}, headers=h)
        assert r.status_code == 409 and "no trajectory" in r.json()["detail"]
        assert client.post("/api/vehicle/guidance", json={"source": 0}, headers=h).status_code == 200
        assert state.session.vehicle.inp[W.IN_GUIDANCE] == 0.0
    finally:
        client.post("/api/control/release", headers=h)


def test_trajectory_guidance_before_the_plan_starts_is_refused(state):
    from fastapi import HTTPException
    from backend.interlocks import check_guidance

    class Feeder:
        tau = None
    state.session.feeder = Feeder()
    try:
        with pytest.raises(HTTPException) as e:
            check_guidance(1, state.session)
        assert e.value.status_code == 409 and "not started" in e.value.detail
        Feeder.tau = 1.0
        check_guidance(1, state.session)
    finally:
        state.session.feeder = None


# ---------------------------------------------------------------- gains
@pytest.mark.parametrize("patch, loc, words", [
    ({"height": {"kp": 0.0}}, ["height", "kp"], "height loop (in flight) unstable with kp = 0"),
    ({"position": {"kp": 50.0}}, ["position", "kp"], "less than or equal to 10"),      # its declared bound
    ({"position": {"kp": 2.0}}, ["position", "kp"], "unstable with kp = 2"),           # in bounds, unstable
    ({"position": {"kd": 0.85}}, ["position", "kd"], "too close to instability"),       # stable, no margin
    ({"height": {"ki_landing": 0.03}}, ["height", "ki_landing"], "height loop (landing)"),
    ({"estimator": {"sonar_filter_rad_s": 0.5}}, ["estimator", "sonar_filter_rad_s"], "height loop"),
])
def test_gain_change_refused_with_the_loop_and_reason(client, state, patch, loc, words):
    h = control(client, "dave")
    try:
        before = client.get("/api/params").json()
        r = client.patch("/api/params", json=patch, headers=h)
        assert r.status_code == 422, r.text
        errors = r.json()["detail"]
        assert any(e["loc"][-len(loc):] == loc and words in e["msg"] for e in errors), errors
        assert client.get("/api/params").json() == before             # nothing applied
    finally:
        client.post("/api/control/release", headers=h)


def test_a_stable_gain_change_applies(client, state):
    h = control(client, "erin")
    try:
        r = client.patch("/api/params", json={"height": {"kp": 0.008}}, headers=h)
        assert r.status_code == 200, r.text
        assert state.session.gains.height.kp == 0.008
        client.patch("/api/params", json={"height": {"kp": 0.0062}}, headers=h)
    finally:
        client.post("/api/control/release", headers=h)


def test_a_mission_with_unstable_gains_overrides_is_refused(client):
    m = yaml.safe_load((MISSION_DIR / "hover.yaml").read_text())
    m.update(name="wobbly", gains_overrides={"height": {"kp": 0.0}})
    r = client.post("/api/missions", json=m, headers=auth())
    assert r.status_code == 422
    assert any(e["loc"][:2] == ["gains_overrides", "height"] and "unstable" in e["msg"] for e in r.json()["detail"])


def test_controller_switch_only_on_the_ground(client, state):
    h = control(client, "fred")
    try:
        _fly(state, [W.Waypoint(0.0, 0.0, 0.5, 0.0, 100.0)])
        state.session.tick_once()                  # the snapshot says airborne
        r = client.patch("/api/params", json={"controller": "pid"}, headers=h)
        assert r.status_code == 409 and "only on the ground" in r.json()["detail"]
        r = client.patch("/api/params", json={"trajectory": {"follower": "so3"}}, headers=h)
        assert r.status_code == 409
        assert state.session.gains.controller == "quanser"
        assert client.post("/api/vehicle/abort", headers=h).status_code == 200
        state.session.tick_once()
        r = client.patch("/api/params", json={"controller": "pid"}, headers=h)
        assert r.status_code == 200, r.text
        client.patch("/api/params", json={"controller": "quanser"}, headers=h)
    finally:
        client.post("/api/control/release", headers=h)


# ---------------------------------------------------------------- battery and mission end
def test_low_battery_warns_then_lands(state):
    s = state.session
    _fly(state, [W.Waypoint(0.0, 0.0, 0.5, 0.0, 1000.0)])
    mon = s.monitors[0]
    levels = mon.levels
    col = s.col["battery_v"]

    def tick_at(volts, seconds):
        for _ in range(int(seconds / s.dt)):
            row = s.vehicle.tick()
            row[col] = volts          # the pack as a sagging battery would read
            mon(s, row)
            s._row = row

    tick_at(levels["warn_v"] - 0.05, 1.0)
    assert s.snapshot()["battery_level"] == "low" and s.vehicle.state != W.ST_LANDING
    tick_at(levels["critical_v"] - 0.05, 0.5 * levels["critical_hold_s"])       # a sag shorter than the hold
    assert s.vehicle.state != W.ST_LANDING
    tick_at(levels["critical_v"] + 0.05, 0.1)
    tick_at(levels["critical_v"] - 0.05, levels["critical_hold_s"] + 0.1)
    assert s.vehicle.state == W.ST_LANDING
    assert s.snapshot()["battery_level"] == "critical" and "battery" in s.snapshot()["interlock"]


def test_finished_waypoint_mission_lands_by_the_settings(state):
    s = state.session
    _fly(state, [W.Waypoint(0.0, 0.0, 0.5, 0.0, 0.5)], land_at_end=True)
    for _ in range(2000):
        s.tick_once()
        if s.vehicle.state == W.ST_LANDING:
            break
    assert s.vehicle.state == W.ST_LANDING and W.LAND_REASONS[int(s.vehicle.fm[W.FM_LAND_REASON])] == "mission_end"
    # without it the vehicle hovers on at the last waypoint
    _fly(state, [W.Waypoint(0.0, 0.0, 0.5, 0.0, 0.5)], land_at_end=False)
    for _ in range(1000):
        s.tick_once()
    assert s.vehicle.state == W.ST_CONT_HOVER


def test_mission_end_landing_mission_over_settings(state):
    from backend.interlocks import land_at_end
    from sim.mission import WaypointMission
    rules = state.settings.interlocks
    m = yaml.safe_load((MISSION_DIR / "scenario1.yaml").read_text())      # says nothing: the station decides
    assert land_at_end(WaypointMission.model_validate(m), rules) is rules.land_at_mission_end
    for own in (True, False):
        assert land_at_end(WaypointMission.model_validate({**m, "land_at_end": own}), rules) is own


# ---------------------------------------------------------------- flyable zone, every kind and entry point
def _idvd():
    return copy.deepcopy(yaml.safe_load((MISSION_DIR / "idvd_obstacle.yaml").read_text()))


def test_idvd_goal_outside_the_zone_is_refused(client):
    m = _idvd()
    m["name"] = "far_goal"
    m["vehicles"][0]["goal"]["position_m"] = [2.8, 0.0, 1.0]
    r = client.post("/api/missions", json=m, headers=auth())
    assert r.status_code == 422
    assert any(e["loc"] == ["vehicles", 0, "goal", "position_m", 0] and "flyable zone" in e["msg"]
               for e in r.json()["detail"])
    m["vehicles"][0]["goal"]["position_m"] = [1.5, 0.0, 1.0]
    m["obstacles"][0]["center_m"] = [8.0, 0.0]
    r = client.post("/api/missions", json=m, headers=auth())
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["obstacles", 0, "center_m"]
    # the planner preview takes the same check
    assert client.post("/api/plan", json=m, headers=auth()).status_code == 422


def test_waypoint_and_hover_outside_the_zone_are_refused(client):
    m = yaml.safe_load((MISSION_DIR / "hover.yaml").read_text())
    m["name"] = "high_hover"
    m["waypoints"][0]["height_m"] = 9.0
    r = client.post("/api/missions", json=m, headers=auth())
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["waypoints", 0, "height_m"]


def test_planned_path_outside_the_zone_is_refused():
    from backend.interlocks import path_zone_errors
    from backend.settings import load_settings
    zone = load_settings().flyable_zone
    import numpy as np
    inside = np.array([[0.0, 0.0, 1.0], [1.0, 0.5, 1.5]])
    assert path_zone_errors(inside, zone) == []
    out = np.vstack([inside, [[0.5, 1.2, 1.0]]])
    (e,) = path_zone_errors(out, zone)
    assert "y = 1.200 m at sample 2" in e["msg"]


def test_qball_sim_refuses_a_waypoint_the_server_refuses(tmp_path, capsys):
    m = yaml.safe_load((MISSION_DIR / "hover.yaml").read_text())
    m["waypoints"][0]["height_m"] = 9.0
    f = tmp_path / "high.yaml"
    f.write_text(yaml.safe_dump(m))
    assert main(["sim", str(f), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "waypoints.0.height_m: 9.0 m is outside the allowed height" in err
    assert not (tmp_path / "out" / "recording.csv").exists()


@pytest.mark.parametrize("command", ["plan", "sim"])
def test_qball_plan_and_sim_refuse_an_idvd_goal_outside_the_zone(tmp_path, capsys, command):
    m = _idvd()
    m["vehicles"][0]["goal"]["position_m"] = [1.5, -1.9, 1.0]
    f = tmp_path / "far.yaml"
    f.write_text(yaml.safe_dump(m))
    args = [command, str(f)] + (["--out", str(tmp_path / "out")] if command == "sim" else [])
    assert main(args) == 2
    assert "vehicles.0.goal.position_m.1: -1.9 m is outside the flyable zone" in capsys.readouterr().err


def test_a_take_off_that_cannot_reach_its_height_lands(state, monkeypatch):
    """backend/interlocks.py: a vehicle too heavy for its rotors (the simulator's mass_error effect: 3x the file's
    mass, so full thrust is below its weight and it never leaves the floor) is still in take_off after
    `takeoff_timeout_s`: the station lands it, in words; the same vehicle at its own mass takes off and flies on."""
    s = state.session
    mon = s.monitors[0]
    monkeypatch.setattr(mon, "rules", mon.rules.model_copy(update={"takeoff_timeout_s": 10.0}))
    from sim.config import apply_overrides
    heavy = apply_overrides(state.sim, {"environment": {"mass_error": {
        "enabled": True, "mass_kg": 3.0 * state.sim.vehicle.mass_kg}}}, "test")
    s.arm("test", [W.Waypoint(0.0, 0.0, 0.5, 0.0, 1000.0)], sim=heavy)
    s.vehicle.set_input("throttle", 0.6)
    states = []
    for _ in range(int(16.0 / s.dt)):            # init 3 s, then take-off up to the 10 s limit
        s.tick_once()
        states.append(s.vehicle.state)
        if s.vehicle.state == W.ST_LANDING:
            break
    assert W.ST_TAKEOFF in states and s.vehicle.state == W.ST_LANDING
    assert states.count(W.ST_TAKEOFF) * s.dt == pytest.approx(10.0, abs=2 * s.dt)
    words = s.snapshot()["interlock"]
    assert words.startswith("take-off:") and "of 0.50 m after 10 s: landing" in words
    assert float(s.snapshot()["mocap_z"]) < 0.1                                    # it never lifted
    # the vehicle at its own mass ends its take-off before the limit (5.7 s to 0.5 m) and is left alone
    _fly(state, [W.Waypoint(0.0, 0.0, 0.5, 0.0, 1000.0)])
    for _ in range(int(5.0 / s.dt)):
        s.tick_once()
    assert s.vehicle.state == W.ST_CONT_HOVER or s.vehicle.state == W.ST_HOVER
    assert s.snapshot()["interlock"] is None
