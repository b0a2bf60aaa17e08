"""`qball serve --vehicle-kind qball --link ...` flies `qball emulate` over loopback TCP, through the same REST API.

Two flights in a row (the emulator restarts its onboard side when the station arms again), the link's
health in the status, and both recordings: the session's per flight and the link's both-directions one.
The layout's watchdog is raised to 10 s here so a loaded machine stalling either process cannot fake a
link loss (that a loss lands the vehicle is tested in test_link_faults.py with the real 200 ms).
"""
import argparse
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from backend.commands.serve import build
from sim.config import CONFIG_DIR
from sim.readers import read_recording

from server_fixtures import TOKEN, auth, wait_for

pytestmark = pytest.mark.e2e       # the station and `qball emulate` as separate processes


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def station(tmp_path):
    layout = yaml.safe_load((CONFIG_DIR / "link" / "default.yaml").read_text())
    layout["timing"]["watchdog_s"] = 10.0
    lf = tmp_path / "layout.yaml"
    lf.write_text(yaml.safe_dump(layout))
    uri = f"tcpip://127.0.0.1:{free_port()}"
    args = argparse.Namespace(settings=None, host=None, port=None, viser_port=None, data_dir=tmp_path / "data",
                              token=TOKEN, config=None, seed=0, speed=1.0, vehicle="qball", link=uri,
                              link_role="server", link_layout=lf, link_peer=None)
    state, app = build(args)
    state.session.start()
    emu = subprocess.Popen([sys.executable, "-m", "backend.cli", "emulate", "--connect", uri, "--layout", str(lf),
                            "--seed", "3", "--status-every", "0"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    yield state, app, tmp_path
    emu.terminate()
    try:
        emu.wait(10)
    except subprocess.TimeoutExpired:
        emu.kill()
    state.session.stop()


def test_server_flies_the_emulator_twice(station):
    from fastapi.testclient import TestClient

    state, app, tmp = station
    with TestClient(app) as c:
        wait_for(lambda: c.get("/api/status").json()["telemetry"]["link"].get("connected"), timeout=30)
        h = auth(c.post("/api/control/acquire", json={"operator": "t"}, headers=auth()).json()["lease"])
        names = []
        for _ in range(2):
            r = c.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h)
            assert r.status_code == 200, r.text
            names.append(r.json()["recording"])
            c.post("/api/vehicle/takeoff", headers=h)
            # hover at 0.5 m reached: the state machine (at the station) is at the waypoint
            tel = wait_for(lambda: (t := c.get("/api/status").json()["telemetry"])["fsm_state"] in (3, 4) and t,
                           timeout=60, period=0.1)
            assert abs(tel["sonar"] - 0.5) < 0.1 and tel["link"]["emulated"] is True
            c.post("/api/vehicle/land", headers=h)
            wait_for(lambda: c.get("/api/status").json()["telemetry"]["fsm_state"] == 6, timeout=60, period=0.1)
        # the recording closes record_tail_s after landing, and is complete once its writer has written it all
        wait_for(lambda: c.get("/api/status").json()["recording"] is None, timeout=60, period=0.1)
        wait_for(lambda: not state.session.recordings_being_written(), timeout=60, period=0.1)
        health = c.get("/api/status").json()["telemetry"]["link"]
    assert health["link_lost_events"] == 0
    for n in names:
        rec = read_recording(tmp / "data" / "recordings" / n)
        assert rec["fsm_state"].max() == 6, (n, names, sorted(set(rec["fsm_state"])), len(rec))
        assert rec["sonar"][rec["fsm_state"] == 3].mean() == pytest.approx(0.5, abs=0.05)
    link = [p for p in (tmp / "data" / "recordings").glob("*_link.csv")]
    assert len(link) == 1
    both = read_recording(link[0])
    assert any(c.startswith("tx_") for c in both.names)
