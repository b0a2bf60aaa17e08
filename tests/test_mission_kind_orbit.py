"""The orbit mission kind (sim/missions/orbit.py): its reference, its refusals, its .plan mapping, flown.

Physics, by hand (W: x North, y West, z Up; the Qball-X4's file: g 9.81 m/s^2, max_tilt_deg 5):
- on the circle at cruise: speed V, centripetal acceleration V^2 / r, tilt atan(V^2 / (r g));
- the fastest orbit the tilt limit allows: V_max = sqrt(g r tan(5 deg)) (0.718 m/s at r = 0.6 m);
- a lap takes 2 pi r / V (7.54 s at r = 0.6 m, V = 0.5 m/s), whatever steady error the follower keeps
  (an error that turns with the vehicle does not change its mean angular rate).
Flown tolerances are the project's own: the radius within `trajectory.replan.threshold_m` (configs/gains:
the discrepancy past which the station calls a vehicle off its reference and re-plans; an orbit is never
re-planned, so it must stay inside it), the height within the state machine's `takeoff_tolerance_m`
(configs/guidance/waypoint_fsm.yaml: "at height"), the lap time within 1 % (the fit of the angle over
more than a lap: its noise is the position noise over the radius, millimetres over 0.6 m).
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from backend.cli import main
from sim.config import load_sim_config
from sim.control.gains import gains_for
from sim.guidance.waypoints import load_fsm_config
from sim.missions import kind_named
from sim.missions.orbit import OrbitMission, orbit_reference, plan_orbit
from sim.missions.qgc_plan import FRAME_LOCAL_ENU, FRAME_LOCAL_NED, PlanError
from sim.missions import convert_plan, mission_to_plan
from server_fixtures import auth, client_for, control, make_state, wait_for

G = 9.81
ORBIT = {"name": "ring", "kind": "orbit", "center_m": [0.25, -0.25], "radius_m": 0.6, "height_m": 0.8, "laps": 1.5,
         "speed_m_s": 0.5, "ramp_s": 2.0, "hover_before_s": 1.0, "land_at_end": True}


def test_the_reference_is_the_circle_at_the_speed_from_rest_to_rest():
    m = OrbitMission.model_validate(ORBIT)
    ref = orbit_reference(m, G, 1.4)
    r = np.hypot(ref.position[:, 0] - 0.25, ref.position[:, 1] + 0.25)
    assert np.allclose(r, 0.6, atol=1e-12) and np.allclose(ref.position[:, 2], 0.8)
    speed = np.linalg.norm(ref.velocity, axis=1)
    assert speed[0] == 0 and speed[-1] == pytest.approx(0, abs=1e-12)           # rest to rest
    cruise = (ref.t > 2.0) & (ref.t < ref.t[-1] - 2.0)
    assert np.allclose(speed[cruise], 0.5)
    a = np.linalg.norm(ref.acceleration[cruise], axis=1)
    assert np.allclose(a, 0.5 ** 2 / 0.6)                                          # V^2 / r, inward
    inward = np.column_stack([0.25 - ref.position[cruise, 0], -0.25 - ref.position[cruise, 1]])
    assert np.all(np.einsum("ij,ij->i", inward, ref.acceleration[cruise, :2]) > 0)
    tilt = np.degrees(np.arccos(np.cos(ref.attitude[cruise, 0]) * np.cos(ref.attitude[cruise, 1])))
    assert np.allclose(tilt, math.degrees(math.atan(0.5 ** 2 / (0.6 * G))), atol=1e-9)
    # 1.5 laps of arc: 1.5 x 2 pi r; the time, cruise plus the two ramps (each at half speed on average)
    assert m.arc_m == pytest.approx(1.5 * 2 * math.pi * 0.6)
    assert ref.t[-1] == pytest.approx(m.arc_m / 0.5 + 2.0, abs=1 / 200)
    turned = np.unwrap(np.arctan2(ref.position[:, 1] + 0.25, ref.position[:, 0] - 0.25))
    assert turned[-1] - turned[0] == pytest.approx(1.5 * 2 * math.pi)              # ccw: the angle grows
    # velocity is the derivative of position (the follower's feed-forward must agree with its set-point)
    dp = np.gradient(ref.position[:, :2], ref.t, axis=0)
    assert np.abs(dp[1:-1] - ref.velocity[1:-1, :2]).max() < 1e-3
    cw = orbit_reference(OrbitMission.model_validate({**ORBIT, "direction": "cw"}), G, 1.4)
    assert np.unwrap(np.arctan2(cw.position[:, 1] + 0.25, cw.position[:, 0] - 0.25))[-1] < 0


def test_the_tilt_limit_sets_the_fastest_orbit():
    vehicle = load_sim_config().vehicle
    assert vehicle.max_tilt_deg == 5.0 and vehicle.gravity_m_s2 == G
    v_max = math.sqrt(G * 0.6 * math.tan(math.radians(5.0)))            # 0.718 m/s
    slow = plan_orbit(OrbitMission.model_validate({**ORBIT, "speed_m_s": 0.97 * v_max, "ramp_s": 10.0, "laps": 3}), vehicle)
    fast = plan_orbit(OrbitMission.model_validate({**ORBIT, "speed_m_s": 1.03 * v_max, "ramp_s": 10.0, "laps": 3}), vehicle)
    assert slow.feasible and not fast.feasible
    assert "speed_m_s" in fast.report["infeasible_reason"] and f"{v_max:.2f} m/s" in fast.report["infeasible_reason"]


@pytest.fixture(scope="module")
def state(tmp_path_factory):
    s = make_state(tmp_path_factory.mktemp("orbit"), realtime=False, start=False)
    yield s
    s.session.stop()


@pytest.fixture()
def client(state):
    with client_for(state) as c:
        yield c


def test_upload_list_kinds_and_export_over_rest(client):
    r = client.post("/api/missions", json=ORBIT, headers=auth())
    assert r.status_code in (200, 201), r.text
    assert r.json() == {"stored": "ring", "kind": "orbit"}
    listed = {m["name"]: m for m in client.get("/api/missions").json()}
    assert listed["ring"]["kind"] == "orbit" and listed["ring"]["label"] == "orbit r 0.6 m, 1.5 laps"
    kinds = {k["name"]: k for k in client.get("/api/mission-kinds").json()}
    assert kinds["orbit"]["draws"] == ["circle", "plan"] and kinds["orbit"]["flies"] == "reference"
    plan = client.get("/api/missions/ring/plan").json()
    assert [it["command"] for it in plan["mission"]["items"]] == [22, 18, 21]
    loiter = plan["mission"]["items"][1]["params"]          # NED: x North, y East (-W's y), z Down; r < 0: ccw
    assert loiter[0] == pytest.approx(1.5) and loiter[2] == -0.6 and loiter[4:7] == [0.25, 0.25, -0.8]


@pytest.mark.parametrize("change, field", [
    ({"radius_m": -1.0}, "radius_m"),
    ({"speed_m_s": 0.0}, "speed_m_s"),
    ({"duration_s": 20.0}, None),                            # laps and duration_s: give one
    ({"laps": 0.05}, None),                                  # too short for the ramps
    ({"center_m": [1.8, 0.0]}, "center_m"),                  # the circle leaves the zone (x up to 2.0 m)
    ({"height_m": 2.5}, "height_m"),
    ({"speed_m_s": 0.9, "ramp_s": 10.0, "laps": 3}, "speed_m_s"),   # beyond the tilt limit (0.72 m/s at r 0.6 m)
    ({"direction": "up"}, "direction"),
])
def test_bad_orbit_input_is_a_422_naming_the_field(client, change, field):
    r = client.post("/api/missions", json={**ORBIT, "name": "bad", **change}, headers=auth())
    assert r.status_code == 422, r.text
    errors = r.json()["detail"]
    if field is not None:
        assert any(field in map(str, e["loc"]) for e in errors), errors
    else:
        assert any("laps" in e["msg"] or "duration_s" in e["msg"] for e in errors), errors
    assert client.get("/api/missions/bad").status_code == 404


@pytest.mark.parametrize("frame", [FRAME_LOCAL_NED, FRAME_LOCAL_ENU])
@pytest.mark.parametrize("extra", [{}, {"direction": "cw", "land_at_end": False, "start_angle_deg": 90.0},
                                   {"laps": None, "duration_s": 20.0, "land_at_end": None}])
def test_plan_round_trip(frame, extra):
    doc = OrbitMission.model_validate({**ORBIT, **extra}).model_dump(mode="json")
    plan = mission_to_plan(doc, frame)
    back, notes = convert_plan(json.loads(json.dumps(plan)), "ring")
    assert notes == [] and OrbitMission.model_validate(back) == OrbitMission.model_validate(doc)
    assert mission_to_plan(back, frame) == plan


def test_a_plain_loiter_turns_plan_reads_as_an_orbit():
    """A .plan from QGroundControl (no qball key): take-off, 2 turns of radius 0.5 m clockwise, land."""
    item = lambda c, p: {"type": "SimpleItem", "command": c, "frame": 1, "params": p}   # noqa: E731
    plan = {"fileType": "Plan", "mission": {"cruiseSpeed": 0.4, "items": [
        item(22, [0, 0, 0, None, 0.5, 0.0, -1.0]), item(18, [2, 0, 0.5, None, 0.0, 0.0, -1.0]),
        item(178, [1, 0.4, -1, 0, 0, 0, 0]), item(21, [0, 0, 0, None, 0.5, 0, 0])]}}
    doc, notes = convert_plan(plan, "qgc")
    m = OrbitMission.model_validate(doc)
    assert (m.laps, m.radius_m, m.direction, m.height_m, m.speed_m_s, m.land_at_end) == (2, 0.5, "cw", 1.0, 0.4, True)
    assert m.start_angle_deg == 0.0 and "178 (DO_CHANGE_SPEED) dropped" in notes[0]
    plan["mission"]["items"].insert(2, item(16, [0, 0, 0, None, 1.0, 0.0, -1.0]))
    with pytest.raises(PlanError, match=r"items\[2\].command: 16 .* does not map to an orbit"):
        convert_plan(plan, "qgc")


def test_cli_export_import_round_trip(tmp_path):
    src = tmp_path / "ring.yaml"
    src.write_text(yaml.safe_dump(ORBIT))
    assert main(["mission", "export", str(src), "--plan", str(tmp_path / "ring.plan")]) == 0
    assert main(["mission", "import", str(tmp_path / "ring.plan"), "--out", str(tmp_path / "back.yaml")]) == 0
    assert OrbitMission.model_validate(yaml.safe_load((tmp_path / "back.yaml").read_text())) == \
        OrbitMission.model_validate(ORBIT)


def _tolerances():
    sim = load_sim_config()
    return gains_for(sim.vehicle).trajectory.replan.threshold_m, load_fsm_config().takeoff_tolerance_m


@pytest.mark.slow
@pytest.mark.parametrize("direction", ["ccw", "cw"])
def test_qball_sim_flies_the_orbit(tmp_path, direction):
    radius_tol, height_tol = _tolerances()
    src = tmp_path / "ring.yaml"
    src.write_text(yaml.safe_dump({**ORBIT, "direction": direction}))
    assert main(["sim", str(src), "--out", str(tmp_path / "out"), "--seed", "3", "--no-figures"]) == 0
    met = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert met["aborted"] is None and met["direction_flown"] == direction
    assert met["radius_error_max_m"] < radius_tol and met["height_error_max_m"] < height_tol
    expected = 2 * math.pi * 0.6 / 0.5                                   # 7.54 s
    assert met["lap_time_expected_s"] == pytest.approx(expected)
    assert met["lap_time_s"] == pytest.approx(expected, rel=0.01)
    assert (tmp_path / "out" / "recording.csv").stat().st_size > 0


@pytest.mark.slow
def test_fly_the_orbit_from_the_console(tmp_path):
    """Upload, arm and take off like any mission: take-off to the start on the circle, hover, the orbit, land."""
    from sim.readers import read_recording

    radius_tol, height_tol = _tolerances()
    s = make_state(tmp_path, realtime=False)
    try:
        with client_for(s) as c:
            h = control(c)
            assert c.post("/api/missions", json=ORBIT, headers=auth()).status_code in (200, 201)
            r = c.post("/api/vehicle/arm", json={"mission": "ring"}, headers=h)
            assert r.status_code == 200, r.text
            assert r.json()["plan"]["feasible"] is True
            name = r.json()["recording"]
            ov = c.get("/api/mission/overview").json()
            assert ov["kind"] == "orbit" and ov["view"]["draws"] == ["circle", "plan"]
            assert ov["shapes"]["circle"] == {"center_m": [0.25, -0.25], "radius_m": 0.6, "height_m": 0.8,
                                              "direction": "ccw"}
            path = np.array(ov["plan"]["path"])          # the map's dashed plan line: the circle
            assert np.allclose(np.hypot(path[:, 0] - 0.25, path[:, 1] + 0.25), 0.6, atol=2e-4)   # rounded to 0.1 mm
            r = c.post("/api/vehicle/takeoff", headers=h)
            assert r.status_code == 200, r.text
            wait_for(lambda: s.session.feeder.t_start is not None, timeout=120)
            assert s.session.feeder.settings.enabled is False          # an orbit is never re-planned
            wait_for(lambda: c.get("/api/status").json()["telemetry"]["fsm_state"] == 6, timeout=240)
            assert c.get("/api/status").json()["telemetry"]["land_reason_name"] == "mission_end"
            wait_for(lambda: name not in s.session.recordings_being_written(), timeout=240)
        rec = read_recording(tmp_path / "recordings" / name)
        follow = (rec["guidance"] == 1) & (rec["fsm_state"] <= 4)
        t = rec["t"][follow] - rec["t"][follow][0]
        cruise = (t > 2.0) & (t < t[-1] - 2.0 - 5.0)        # the ramps, and the hover after the plan
        r_xy = np.hypot(rec["true_x"][follow] - 0.25, rec["true_y"][follow] + 0.25)
        assert np.abs(r_xy[cruise] - 0.6).max() < radius_tol
        assert np.abs(rec["true_z"][follow][cruise] - 0.8).max() < height_tol
    finally:
        s.session.stop()


def test_the_kind_is_registered_with_its_view():
    k = kind_named("orbit")
    assert k.flies == "reference" and not k.replans and k.no_plan is None
    assert k.shapes(ORBIT)["circle"]["radius_m"] == 0.6 and k.summary(ORBIT) == "orbit r 0.6 m, 1.5 laps"


@pytest.mark.e2e
@pytest.mark.skipif(not __import__("pathlib").Path("/usr/bin/chromium").exists(), reason="Debian chromium not installed")
def test_the_console_lists_arms_draws_and_flies_the_orbit(tmp_path):
    """In a real headless Chromium: the orbit uploaded in the editor, listed with its kind's words, armed,
    drawn on the map as its circle (the plan's dashed purple line), taken off until its plan runs, landed."""
    import sys
    from pathlib import Path

    from playwright.sync_api import expect, sync_playwright

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "docs"))
    from screenshots import operator_login, start_server

    state, url, stop = start_server(tmp_path, speed=8.0, view=False)
    try:
        with sync_playwright() as p:
            b = p.chromium.launch(executable_path="/usr/bin/chromium", args=["--headless", "--no-sandbox", "--disable-gpu"])
            page = b.new_page(viewport={"width": 1280, "height": 800})
            page.set_default_timeout(180_000)
            errors = []
            page.on("pageerror", lambda e: errors.append(str(e)))
            operator_login(page, url, "orbit")
            page.click("[data-tab=files]")
            page.fill("#mission-text", json.dumps(ORBIT))
            page.click("#upload")
            expect(page.locator("#upload-status")).to_contain_text("stored ring")
            expect(page.locator("#mission-list option[value=ring]")).to_have_text("ring (orbit r 0.6 m, 1.5 laps)")
            page.click("#arm")
            expect(page.locator("#command-status")).to_contain_text("Armed ring: plan ready", timeout=180_000)
            expect(page.locator("#progress-text")).to_contain_text("planned")
            layers = page.evaluate("missionLayers(overview)")
            assert layers["waypoints"] == [] and len(layers["plan"]) > 10
            # the map: purple (#6a1b9a) pixels of the dashed plan line, on the circle's ring only
            ring = page.evaluate("""() => { const c = document.getElementById('map'), d = c.getContext('2d')
                .getImageData(0, 0, c.width, c.height).data; let n = 0;
                for (let i = 0; i < d.length; i += 4) if (Math.abs(d[i] - 0x6a) < 12 && Math.abs(d[i + 1] - 0x1b) < 12
                    && Math.abs(d[i + 2] - 0x9a) < 12) n++; return n; }""")
            assert ring > 100
            page.click("#takeoff")
            expect(page.locator("#progress-text")).to_contain_text("plan time", timeout=180_000)
            page.click("#land")
            expect(page.locator("#fsm")).to_have_attribute("data-state", "landed", timeout=180_000)
            assert not errors, errors
            b.close()
    finally:
        stop()
