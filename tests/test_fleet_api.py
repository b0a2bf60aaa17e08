"""Two vehicles in one station: each its own state machine, telemetry, recording and controls (`?vehicle=`),
the thesis' two-vehicle exchange armed on both with their planned trajectories, and their separation."""
import json
import math

import numpy as np
import pytest

from backend.fleet import SeparationMonitor
from backend.state import build_state
from backend.commands.serve import seed_missions
from backend.settings import load_settings
from server_fixtures import TOKEN, client_for, control, wait_for
from sim.readers import read_recording

QB2_HOME = (0.0, -1.0, 0.0)        # configs/server.yaml


def two_vehicles(tmp_path, speed):
    settings = load_settings().model_copy(update={"data_dir": tmp_path, "operator_token": TOKEN})
    state = build_state(settings, seed=1, speed=speed, vehicles=2)
    seed_missions(state)
    state.start()
    for s in state.sessions.values():
        assert s.running.wait(60), s.error
    return state


@pytest.fixture
def fleet2(tmp_path):
    state = two_vehicles(tmp_path, speed=10.0)
    yield state
    state.stop()


def test_each_vehicle_its_own_session_telemetry_and_recording(fleet2, tmp_path):
    with client_for(fleet2) as c:
        f = c.get("/api/fleet").json()
        assert [v["name"] for v in f["vehicles"]] == ["qb1", "qb2"]
        assert f["vehicles"][1]["position_m"] == pytest.approx(QB2_HOME, abs=0.05)
        wait_for(lambda: c.get("/api/fleet").json()["separation"][0]["now_m"] is not None)
        sep = c.get("/api/fleet").json()["separation"][0]
        assert (sep["a"], sep["b"]) == ("qb1", "qb2") and sep["now_m"] == pytest.approx(1.0, abs=0.05)
        assert sep["contact_m"] == pytest.approx(0.6)          # two 0.3 m cages

        assert c.get("/health").json()["vehicles"] == {"qb1": "running", "qb2": "running"}
        r = c.get("/api/status", params={"vehicle": "qb9"})
        assert r.status_code == 404 and "qb1, qb2" in r.json()["detail"]
        h = control(c)
        r = c.post("/api/vehicle/arm", params={"vehicle": "qb2"}, json={"mission": "hover"}, headers=h)
        assert r.status_code == 200, r.text
        assert r.json()["recording"].endswith("_hover_qb2.csv.gz")
        assert c.get("/api/status", params={"vehicle": "qb2"}).json()["mission"] == "hover"
        assert c.get("/api/status").json()["mission"] is None           # qb1 untouched
        with c.websocket_connect("/ws/telemetry?vehicle=qb2") as ws:
            snap = json.loads(ws.receive_text())
        assert snap["vehicle"] == "qb2" and snap["mission"] == "hover"
        assert c.post("/api/vehicle/takeoff", params={"vehicle": "qb2"}, headers=h).status_code == 200
        wait_for(lambda: (c.get("/api/status", params={"vehicle": "qb2"}).json()["telemetry"]["mocap_z"] or 0) > 0.3)
        assert c.get("/api/status").json()["telemetry"]["fsm_state_name"] == "initialize"   # qb1 on the floor
        assert c.get("/api/history", params={"vehicle": "qb2", "seconds": 5}).json()["true_z"][-1] > 0.3
        assert max(c.get("/api/history", params={"seconds": 5}).json()["true_z"]) < 0.05
        name = r.json()["recording"]
        assert next(x for x in c.get("/api/recordings").json() if x["name"] == name)["recording_now"]
        assert c.post("/api/vehicle/abort", params={"vehicle": "qb2"}, headers=h).status_code == 200
        wait_for(lambda: not fleet2.sessions["qb2"].recordings_being_written())    # its writer has finished
    rec = read_recording(tmp_path / "recordings" / name)
    assert rec.meta["vehicle_name"] == "qb2" and np.nanmax(rec["true_z"]) > 0.3


@pytest.mark.slow
def test_the_exchange_arms_both_vehicles_which_swap_places_apart(fleet2, tmp_path):
    """idvd_exchange: qb1 flies qball_a's plan, qb2 qball_b's; their plans start together once both hover at
    their starts; each ends at the other's start, and (aligned on plan time) they never come closer than
    the two cages, as planned with min_separation_m."""
    with client_for(fleet2) as c:
        h = control(c)
        r = c.post("/api/vehicle/arm", params={"vehicle": "qb2"}, json={"mission": "idvd_exchange"}, headers=h)
        assert r.status_code == 200, r.text
        armed = r.json()["vehicles"]
        assert {n: v["plan"] for n, v in armed.items()} == {"qb1": "qball_a", "qb2": "qball_b"}
        assert c.get("/api/fleet").json()["mission"]["min_separation_m"] == 1.0
        for n in ("qb1", "qb2"):
            ov = c.get("/api/mission/overview", params={"vehicle": n}).json()
            assert ov["plan"] is not None
        # the plan paths are each vehicle's own: qb1 starts West-North, qb2 East-South
        assert c.get("/api/mission/overview", params={"vehicle": "qb1"}).json()["plan"]["path"][0][0] < 0
        assert c.get("/api/mission/overview", params={"vehicle": "qb2"}).json()["plan"]["path"][0][0] > 0
        assert c.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h).status_code == 200   # re-arm qb1 alone
        assert c.post("/api/vehicle/arm", json={"mission": "idvd_exchange"}, headers=h).status_code == 200
        feeders = {n: s.feeder for n, s in fleet2.sessions.items()}
        c.post("/api/vehicle/takeoff", params={"vehicle": "qb1"}, headers=h)
        wait_for(lambda: fleet2.sessions["qb1"].snapshot()["fsm_state_name"] == "continuous_hover", timeout=180)
        assert feeders["qb1"].t_start is None           # waits at its start for qb2
        c.post("/api/vehicle/takeoff", params={"vehicle": "qb2"}, headers=h)
        wait_for(lambda: all(f.t_start is not None for f in feeders.values()), timeout=180)
        duration = float(feeders["qb1"].plan.reference.t[-1])
        wait_for(lambda: all((f.tau or 0) > duration + 2 for f in feeders.values()), timeout=180)
        sep = c.get("/api/fleet").json()["separation"][0]
        assert sep["min_m"] is not None and sep["min_m"] <= sep["now_m"]
        names = {n: s.recording_name for n, s in fleet2.sessions.items()}
        for n in ("qb1", "qb2"):
            assert c.post("/api/vehicle/land", params={"vehicle": n}, headers=h).status_code == 200
        wait_for(lambda: all(s.recording_name is None for s in fleet2.sessions.values()), timeout=180)
    recs = {n: read_recording(tmp_path / "recordings" / names[n]) for n in names}
    goals = {"qb1": (1.5, -0.6, 1.0), "qb2": (-1.5, 0.6, 1.0)}
    tracks = {}
    for n, rec in recs.items():
        assert rec.meta["vehicle_name"] == n
        follow = (rec["guidance"] == 1) & (rec["fsm_state"] <= 4)
        t = rec["t"][follow] - feeders[n].t_start
        p = np.column_stack([rec["true_x"], rec["true_y"], rec["true_z"]])[follow]
        assert np.linalg.norm(p[-1] - goals[n]) < 0.15
        tracks[n] = (t, p)
    t = np.arange(0.0, duration, 0.05)
    a = np.column_stack([np.interp(t, tracks["qb1"][0], tracks["qb1"][1][:, k]) for k in range(3)])
    b = np.column_stack([np.interp(t, tracks["qb2"][0], tracks["qb2"][1][:, k]) for k in range(3)])
    assert np.linalg.norm(a - b, axis=1).min() > 0.6


class _Fake:
    def __init__(self):
        self.snap = None

    def snapshot(self):
        return self.snap


def _snap(x, y, z, rec="r.csv", t=0.0):
    return {"mocap_x": x, "mocap_y": y, "mocap_z": z, "true_x": None, "true_y": None, "true_z": None,
            "recording": rec, "t": t}


def test_separation_now_minimum_and_reset_on_a_new_flight():
    a, b = _Fake(), _Fake()
    mon = SeparationMonitor({"a": a, "b": b}, {"a": 0.3, "b": 0.3}, rate_hz=50)
    a.snap, b.snap = _snap(0, 0, 1), _snap(3, 4, 1)
    mon.sample()
    assert mon.report()[0]["now_m"] == 5.0 and mon.report()[0]["min_m"] == 5.0
    b.snap = _snap(0, 2, 1, t=1.0)
    a.snap = _snap(0, 0, 1, t=1.0)
    mon.sample()
    b.snap = _snap(None, None, None)                    # a lost motion-capture sample: the last position holds
    mon.sample()
    r = mon.report()[0]
    assert r["now_m"] == 2.0 and r["min_m"] == 2.0 and r["min_at_t_s"] == 1.0
    b.snap = _snap(0, 6, 1)
    mon.sample()
    assert mon.report()[0]["min_m"] == 2.0 and mon.report()[0]["now_m"] == 6.0
    a.snap = _snap(0, 0, 1, rec="next.csv")             # a new flight of a: its pair's minimum starts again
    mon.sample()
    assert mon.report()[0]["min_m"] == 6.0
    assert math.isclose(mon.report()[0]["contact_m"], 0.6)


def test_serve_vehicles_from_the_settings_each_with_its_vehicle_file(tmp_path):
    """`qball serve --vehicles 2 --settings FILE`: the second vehicle is a Crazyflie (its vehicle file), so its
    routes see its own airframe and gains; asking for more vehicles than the settings name is one clear line."""
    import argparse

    import yaml
    from fastapi.testclient import TestClient

    from backend.errors import UserError
    from backend.commands.serve import build
    from sim.config import CONFIG_DIR, ConfigError

    doc = yaml.safe_load((CONFIG_DIR / "server.yaml").read_text())
    doc["vehicles"] = [{"name": "qb", "start_position_m": [0.0, 0.0, 0.0]},
                       {"name": "cf", "start_position_m": [0.5, 0.5, 0.0],
                        "vehicle_file": str(CONFIG_DIR / "vehicle" / "crazyflie21.yaml")}]
    settings = tmp_path / "server.yaml"
    settings.write_text(yaml.safe_dump(doc))
    args = argparse.Namespace(settings=settings, host=None, port=None, viser_port=None, data_dir=tmp_path / "data",
                              token=TOKEN, config=None, gains=None, seed=0, speed=1.0, vehicle="sim", link=None,
                              link_role="server", link_layout=None, vehicle_file=None, vehicles=2)
    state, app = build(args)
    assert list(state.sessions) == ["qb", "cf"]
    with TestClient(app) as c:
        fleet = {v["name"]: v for v in c.get("/api/fleet").json()["vehicles"]}
        assert fleet["qb"]["airframe"] == "qball_x4" and fleet["cf"]["airframe"] == "crazyflie21"
        qb, cf = (c.get("/api/params", params={"vehicle": n}).json() for n in ("qb", "cf"))
        assert qb != cf and cf == state.sessions["cf"].gains.model_dump()
    assert state.sessions["cf"].snapshot() is None          # not started: build() starts no thread
    args.vehicles = 3
    with pytest.raises(UserError, match="--vehicles 3: the server settings name 2 vehicles"):
        build(args)
    doc["vehicles"][1]["name"] = "qb"
    settings.write_text(yaml.safe_dump(doc))
    args.vehicles = 2
    with pytest.raises(ConfigError, match="the name qb is used twice"):
        build(args)
