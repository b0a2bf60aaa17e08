"""`qball serve --vehicle configs/vehicle/crazyflie21.yaml` flies the Crazyflie in the console's loop."""
import argparse

from backend.commands.serve import build
from sim.config import CONFIG_DIR

from server_fixtures import TOKEN, control, wait_for


def test_server_flies_the_crazyflie_hover(tmp_path):
    from fastapi.testclient import TestClient

    args = argparse.Namespace(settings=None, host=None, port=None, viser_port=None, data_dir=tmp_path / "data",
                              token=TOKEN, config=None, gains=None, seed=0, speed=100.0, vehicle="sim", link=None,
                              link_role="server", link_layout=None,
                              vehicle_file=CONFIG_DIR / "vehicle" / "crazyflie21.yaml")
    state, app = build(args)
    assert state.sim.vehicle.name == "crazyflie21"
    state.session.start()
    try:
        with TestClient(app) as c:
            h = control(c)
            assert c.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h).status_code == 200
            assert c.post("/api/vehicle/takeoff", headers=h).status_code == 200
            tel = lambda: c.get("/api/status").json()["telemetry"] or {}   # noqa: E731
            wait_for(lambda: tel().get("fsm_state") == 4, timeout=120)        # continuous hover
            wait_for(lambda: abs((tel().get("mocap_z") or 0.0) - 0.5) < 0.03, timeout=60)
            # the Crazyflie's commands are PWM counts: about its hover command of 36,556 (tests/test_airframe.py)
            assert 30000 < tel()["pwm1"] < 43000
    finally:
        state.session.stop()


def test_server_flies_and_records_a_hexarotor(tmp_path):
    """Six rotors through the console's loop (configs/vehicle/hexarotor.yaml): the session's log row, telemetry,
    the console's motors and the recording follow the airframe."""
    from fastapi.testclient import TestClient
    from sim.readers import read_recording

    hexfile = CONFIG_DIR / "vehicle" / "hexarotor.yaml"
    args = argparse.Namespace(settings=None, host=None, port=None, viser_port=None, data_dir=tmp_path / "data",
                              token=TOKEN, config=None, gains=None, seed=0, speed=100.0, vehicle="sim", link=None,
                              link_role="server", link_layout=None, vehicle_file=hexfile)
    state, app = build(args)
    state.session.start()
    try:
        with TestClient(app) as c:
            h = control(c)
            r = c.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h)
            assert r.status_code == 200
            name = r.json()["recording"]
            assert c.post("/api/vehicle/takeoff", headers=h).status_code == 200
            tel = lambda: c.get("/api/status").json()["telemetry"] or {}   # noqa: E731
            wait_for(lambda: tel().get("fsm_state") == 4, timeout=120)
            wait_for(lambda: abs((tel().get("mocap_z") or 0.0) - 0.5) < 0.05, timeout=60)
            # one motor per rotor in the telemetry, named as the file names them for the console
            assert [k for k in tel() if k.startswith("pwm")] == [f"pwm{i}" for i in range(1, 7)]
            motors = c.get("/api/config").json()["motors"][state.session.name]
            assert [m["label"] for m in motors["rotors"]][::5] == ["R1 front-left", "R6 front-right"]
            assert c.post("/api/vehicle/land", headers=h).status_code == 200
            wait_for(lambda: tel().get("fsm_state") == 6, timeout=120)
        rec = read_recording(tmp_path / "data" / "recordings" / name)
        assert "pwm6" in rec and "true_v6" in rec and "pwm7" not in rec
        assert rec.meta["vehicle"] == "hexarotor"
    finally:
        state.session.stop()
