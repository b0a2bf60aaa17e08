"""The station as a lab flies it: `qball serve --vehicle-kind qball --link ... --natnet HOST:PORT` (built here as the
command builds it) against an emulated Qball whose Optitrack streams NatNet (run in this process so the test
can stop its parts one at a time and see what the vehicle itself does).

- the station's telemetry, chart history and 3D-view data show the motion-capture pose, no `true_*`;
- a gain change over a layout that carries gains answers once the vehicle reports it in force, and a gain
  the layout does not carry (or any gain, over a layout without them) is refused with 409;
- stopping the Optitrack lands the vehicle (reason: motion capture lost), and so does cutting the link.

The link watchdog is 1 s here (200 ms in the lab) and the motion-capture timeout 1.5 s (0.5 s), at the
station and onboard, so a loaded machine (a starved thread) does not fake a loss.
"""
import argparse
import socket
import threading

import numpy as np
import pytest
import yaml
from fastapi.testclient import TestClient

from backend.commands.serve import build
from backend.emulator.natnet_out import natnet_out
from backend.emulator.runner import Emulator
from backend.link.layout import LINK_DIR, load_link_config
from backend.natnet.config import load_natnet_config
from backend.view3d import pose_of, track_of
from sim.flight import LOG_COLUMNS
from sim.guidance import waypoints as W

from server_fixtures import TOKEN, auth, wait_for

WAIT_S = 60.0


OVERRIDE_MISSION = {"name": "tuned", "kind": "waypoints", "duration_s": 30,
                    "waypoints": [{"x_m": 0.0, "y_m": 0.0, "height_m": 0.5, "wait_s": 5.0}]}


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _layout(tmp_path, name: str):
    d = load_link_config(LINK_DIR / name).model_dump(exclude_none=True)
    d["timing"]["watchdog_s"] = 1.0
    for fld in d["host_to_qball"]["fields"]:
        if fld["name"] == "gain_position_kp":
            fld["max"] = 2.0           # this onboard model accepts less than the gains config allows
    f = tmp_path / f"layout_{name}"
    f.write_text(yaml.safe_dump(d))
    return f


def _station(tmp_path, layout, natnet: str | None):
    uri = f"tcpip://127.0.0.1:{free_port()}"
    args = argparse.Namespace(settings=None, host=None, port=None, viser_port=None, data_dir=tmp_path / "data",
                              token=TOKEN, config=None, seed=0, speed=1.0, vehicle="qball", link=uri,
                              link_role="server", link_layout=layout, link_peer=None, natnet=natnet,
                              natnet_config=None, natnet_body=None, natnet_multicast=None)
    state, app = build(args)
    return state, app, uri


@pytest.fixture
def lab(tmp_path, monkeypatch):
    load = W.load_fsm_config
    monkeypatch.setattr(W, "load_fsm_config", lambda *a, **k: load(*a, **k).model_copy(update={"mocap_timeout_s": 1.5}))
    layout = _layout(tmp_path, "thesis_gains.yaml")
    natnet_port = free_port(socket.SOCK_DGRAM)
    state, app, uri = _station(tmp_path, layout, f"127.0.0.1:{natnet_port}")
    state.session.start()
    link = load_link_config(layout)
    out = natnet_out(f"127.0.0.1:{natnet_port}", load_natnet_config(), state.sim, LOG_COLUMNS, seed=2, rate_factor=1.0)
    emu = Emulator("client", uri, link, state.sim, seed=2, mocap_out=out).start()
    stop = threading.Event()
    runner = threading.Thread(target=emu.run, kwargs={"stop": stop}, daemon=True)
    runner.start()
    try:
        with TestClient(app) as c:
            yield state, c, emu
    finally:
        stop.set()
        runner.join(10)
        emu.close()
        state.session.stop()


def _until(c, pred, what: str, period=0.05):
    """The telemetry once pred(telemetry) holds; on timeout an error with the last telemetry seen."""
    last = {}

    def check():
        nonlocal last
        last = c.get("/api/status").json()["telemetry"] or {}
        return pred(last)
    try:
        wait_for(check, timeout=WAIT_S, period=period)
    except AssertionError:
        keep = ("fsm_state_name", "land_reason_name", "sonar", "mocap_x", "mocap_y", "flag_mocap_lost")
        raise AssertionError(f"{what} not reached: {({k: last.get(k) for k in keep})}, link "
                             f"{(last.get('link') or {}).get('mocap')}") from None
    return last


def _hover(c) -> dict:
    # tracked, and trusted by the station's plausibility gate (backend/natnet/gate.py)
    _until(c, lambda t: t.get("link", {}).get("connected") and t["link"]["mocap"]["trusted"], "Optitrack trusted")
    h = auth(c.post("/api/control/acquire", json={"operator": "t"}, headers=auth()).json()["lease"])
    assert c.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h).status_code == 200
    c.post("/api/vehicle/takeoff", headers=h)
    _until(c, lambda t: t["fsm_state"] in (W.ST_HOVER, W.ST_CONT_HOVER), "hover")
    return h


def _tel(c) -> dict:
    return c.get("/api/status").json()["telemetry"]


def _vehicle_landed(emu) -> bool:
    f = emu.onboard.flight
    return f.state == W.ST_LANDED and f.x[2] < 0.05


@pytest.mark.e2e
@pytest.mark.slow
def test_views_show_the_motion_capture_and_gains_are_confirmed_by_the_vehicle(lab):
    state, c, emu = lab
    h = _hover(c)
    tel = _tel(c)
    true_pos = emu.onboard.flight.x[:3]
    assert tel["source"] == "link" and not [k for k in tel if k.startswith("true_")]
    assert tel["link"]["mocap"]["source"] == "natnet" and tel["link"]["mocap"]["problem"] == ""
    assert np.hypot(tel["mocap_x"] - true_pos[0], tel["mocap_y"] - true_pos[1]) < 0.05
    hist = c.get("/api/history", params={"seconds": 5}).json()
    assert hist["source"] == "link" and not [k for k in hist if k.startswith("true_")]
    assert any(v is not None and 0.3 < v < 0.7 for v in hist["mocap_z"])
    # the 3D view's vehicle and trail: from the motion capture
    pos, _ = pose_of(state.session.snapshot())
    assert np.linalg.norm(np.array(pos) - true_pos) < 0.1
    trail = track_of(state.session.history(), state.session.col)
    assert len(trail) > 10 and abs(trail[-1, 2] - 0.5) < 0.1

    # a carried gain: answered when the vehicle flies it
    r = c.patch("/api/params", json={"position": {"kp": 0.8}}, headers=h)
    assert r.status_code == 200, r.text
    assert emu.onboard.flight.gains_cfg.position.kp == 0.8
    assert _tel(c)["link"]["gains"]["in_force"]
    # one the layout leaves onboard, and one the layout's field limits cannot carry
    r = c.patch("/api/params", json={"limits": {"climit": 0.02}}, headers=h)
    assert r.status_code == 409 and "limits.climit: onboard in link layout 'thesis_gains'" in r.json()["detail"]
    r = c.patch("/api/params", json={"position": {"kp": 3.0}}, headers=h)
    assert r.status_code == 422 and "outside [0.0, 2.0]" in r.text and "gain_position_kp" in r.text
    assert emu.onboard.flight.gains_cfg.position.kp == 0.8
    meta = c.get("/api/gains/meta").json()
    where = {f["path"]: f["where"] for f in meta["fields"]}
    assert where["position.kp"] == "station" and where["limits.climit"] == "onboard"


@pytest.mark.e2e
@pytest.mark.slow
def test_a_missions_gains_overrides_are_in_force_on_the_vehicle_when_it_arms(lab):
    state, c, emu = lab
    _until(c, lambda t: t.get("link", {}).get("connected"), "the link")
    h = auth(c.post("/api/control/acquire", json={"operator": "t"}, headers=auth()).json()["lease"])
    m = {**OVERRIDE_MISSION, "gains_overrides": {"position": {"kp": 0.7}}}
    assert c.post("/api/missions", json=m, headers=auth()).status_code == 201
    r = c.post("/api/vehicle/arm", json={"mission": m["name"]}, headers=h)
    assert r.status_code == 200, r.text
    assert emu.onboard.flight.gains_cfg.position.kp == 0.7          # confirmed before the answer
    assert state.session.gains.position.kp == 0.7 and _tel(c)["link"]["gains"]["in_force"]


@pytest.mark.e2e
@pytest.mark.slow
def test_losing_the_optitrack_lands_the_vehicle(lab):
    state, c, emu = lab
    _hover(c)
    emu.mocap_out.close()                  # Motive gone: no more frames
    tel = _until(c, lambda t: t["land_reason_name"] == "mocap_lost", "landing for motion capture lost")
    assert tel["flag_mocap_lost"] == 1
    wait_for(lambda: _vehicle_landed(emu), timeout=WAIT_S, period=0.1)
    _until(c, lambda t: t["fsm_state"] == W.ST_LANDED, "landed")


@pytest.mark.e2e
@pytest.mark.slow
def test_cutting_the_link_lands_the_vehicle(lab):
    state, c, emu = lab
    _hover(c)
    emu.endpoint.close()                   # the stream is gone, the vehicle flies on
    _until(c, lambda t: t["land_reason_name"] == "link_timeout", "landing for link timeout")
    wait_for(lambda: _vehicle_landed(emu), timeout=WAIT_S, period=0.1)
    assert W.LAND_REASONS[int(emu.onboard.flight.fm[W.FM_LAND_REASON])] in ("link_timeout", "mocap_lost")


def test_a_layout_without_gains_shows_them_onboard_and_refuses_a_change(tmp_path):
    state, app, _ = _station(tmp_path, _layout(tmp_path, "default.yaml"), None)
    try:
        with TestClient(app) as c:
            h = auth(c.post("/api/control/acquire", json={"operator": "t"}, headers=auth()).json()["lease"])
            r = c.patch("/api/params", json={"position": {"kp": 0.8}}, headers=h)
            assert r.status_code == 409
            assert "link layout 'thesis' carries no gains" in r.json()["detail"] and "onboard" in r.json()["detail"]
            # a mission's gains_overrides are such a change too: refused at arming, the vehicle untouched
            m = {**OVERRIDE_MISSION, "gains_overrides": {"position": {"kp": 0.8}}}
            assert c.post("/api/missions", json=m, headers=auth()).status_code == 201
            r = c.post("/api/vehicle/arm", json={"mission": m["name"]}, headers=h)
            assert r.status_code == 409 and "carries no gains" in r.json()["detail"]
            assert state.session.mission_name is None
            meta = c.get("/api/gains/meta").json()
            assert {f["where"] for f in meta["fields"]} == {"onboard"} and "read-only" in meta["note"]
            assert c.get("/api/params").json()["position"]["kp"] == state.session.gains.position.kp
    finally:
        state.session.stop()


def test_bad_natnet_options_get_one_line_and_exit_code_2(tmp_path, capsys):
    from backend.cli import main
    assert main(["serve", "--natnet", "127.0.0.1:1510", "--data-dir", str(tmp_path), "--no-view"]) == 2
    assert "--natnet is the lab's Optitrack for a real vehicle" in capsys.readouterr().err
    assert main(["serve", "--vehicle", "qball", "--link", f"tcpip://127.0.0.1:{free_port()}", "--natnet",
                 "127.0.0.1:port", "--data-dir", str(tmp_path), "--no-view"]) == 2
    assert "--natnet '127.0.0.1:port': expected HOST[:PORT]" in capsys.readouterr().err
    assert main(["emulate", "--listen", "tcpip://127.0.0.1:0", "--natnet-out", "127.0.0.1", "--duration", "1"]) == 2
    assert "--natnet-out '127.0.0.1': expected HOST:PORT" in capsys.readouterr().err
    bad = tmp_path / "lab.yaml"
    d = load_natnet_config().model_dump()
    d["frame"]["w_from_optitrack"] = ["+x", "+z", "+y"]
    bad.write_text(yaml.safe_dump(d))
    assert main(["emulate", "--listen", "tcpip://127.0.0.1:0", "--natnet-out", "127.0.0.1:0", "--natnet-config",
                 str(bad), "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert "lab.yaml" in err and "frame.w_from_optitrack" in err and "reflection" in err
