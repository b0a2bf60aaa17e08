"""The vehicle loops in a process of their own (backend/loopproc.py, issue 21 item 4): the station flies through
it as it flew in its own process, a loop process that dies is started again and says so, Land and Abort are taken
while it is down, and the API process's threads step below it without privileges."""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time
from contextlib import contextmanager

import numpy as np
import pytest
import yaml
from fastapi.testclient import TestClient

from backend import loopproc
from backend.loopproc import RowRing
from server_fixtures import TOKEN, auth
from sim.config import CONFIG_DIR
from sim.guidance.waypoints import ST_LANDED


# ---------------------------------------------------------------- the shared-memory ring (no process needed)
def test_the_ring_gives_the_latest_row_and_the_flight_history_decimated():
    ring = RowRing(3, 40, create=True, margin=8)
    reader = RowRing(3, 40, name=ring.name, margin=8)          # as the API process attaches to the loop process's rows
    try:
        assert reader.latest() == (0, None)
        assert reader.history(10, 4).shape == (0, 3)
        for k in range(10):
            ring(np.array([k, 2.0 * k, -k], float))
        n, row = reader.latest()
        assert n == 10 and row.tolist() == [9.0, 18.0, -9.0]
        ring.mark_flight()                             # an Arm: the history starts again
        for k in range(10, 23):
            ring(np.array([k, 0.0, 0.0]))
        h = reader.history(100, 4)
        assert h[:, 0].tolist() == [10.0, 14.0, 18.0, 22.0]   # every 4th back from the latest, oldest first
        assert reader.history(2, 4)[:, 0].tolist() == [18.0, 22.0]
        row[0] = 99.0                                  # a copy: the ring is not the reader's to write
        assert reader.latest()[1][0] == 22.0
    finally:
        reader.close()
        ring.close(unlink=True)


def test_the_ring_never_hands_out_a_slot_the_writer_may_be_overwriting():
    cap = loopproc.RING_MARGIN_ROWS + 100
    ring = RowRing(1, cap, create=True)          # the station's margin
    try:
        for k in range(3 * cap + 7):                   # wrapped around three times
            ring(np.array([float(k)]))
        h = ring.history(10_000, 1)[:, 0]
        n = 3 * cap + 7
        # consecutive rows, the latest last, at most capacity - margin of them
        assert h[-1] == n - 1 and np.all(np.diff(h) == 1) and len(h) == cap - loopproc.RING_MARGIN_ROWS
    finally:
        ring.close(unlink=True)


# ---------------------------------------------------------------- a station whose loop runs in its own process
def _args(tmp_path, **settings) -> argparse.Namespace:
    path = None
    if settings:
        doc = yaml.safe_load((CONFIG_DIR / "server.yaml").read_text())
        doc.update(settings)
        path = tmp_path / "server.yaml"
        path.write_text(yaml.safe_dump(doc))
    return argparse.Namespace(settings=path, host=None, port=None, viser_port=None, data_dir=tmp_path / "data",
                              token=TOKEN, config=None, seed=0, speed=4.0, vehicle=None, vehicle_file=None,
                              link=None, link_role=None, link_layout=None, link_peer=None)


@contextmanager
def station(tmp_path, **settings):
    from backend.commands.serve import build
    state, app = build(_args(tmp_path, **settings), loop_process=True)
    state.start()
    try:
        with TestClient(app) as client:
            lease = client.post("/api/control/acquire", json={"operator": "t"}, headers=auth()).json()["lease"]
            yield state, client, auth(lease)
    finally:
        state.stop()


def _wait(fn, timeout_s=30.0, what=""):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        out = fn()
        if out:
            return out
        time.sleep(0.05)
    raise AssertionError(f"not within {timeout_s} s: {what}")


def _telemetry(client):
    return client.get("/api/status").json()["telemetry"] or {}




@pytest.mark.e2e
def test_the_station_flies_through_its_loop_process(tmp_path):
    with station(tmp_path) as (state, client, h):
        s = state.session
        assert not s.loop_here and state.loop_process.alive and state.loop_process.pid != os.getpid()
        health = client.get("/health").json()
        assert health["status"] == "ok" and health["loop_process"]["running"] and health["loop"]["ticks"] > 0
        # the telemetry frame is the in-process station's, field for field
        from backend.session import telemetry_fields
        snap = _telemetry(client)
        assert set(telemetry_fields(s.log_layout, True)) <= set(snap) and snap["battery_level"] == "ok"
        assert snap["link"] == {"connected": True, "kind": "embedded simulator"}

        # a gain change goes to the loop process and is in force for the next flight's recording
        r = client.patch("/api/params", json={"limits": {"vlimit": 0.45}}, headers=h)
        assert r.status_code == 200, r.text
        r = client.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h)
        assert r.status_code == 200, r.text
        rec = r.json()["recording"]
        assert client.get("/api/status").json()["recording"] == rec
        assert client.post("/api/vehicle/takeoff", headers=h).status_code == 200
        _wait(lambda: (_telemetry(client).get("mocap_z") or 0) > 0.3, what="the vehicle climbs")
        hist = client.get("/api/history", params={"seconds": 30}).json()
        t = np.array(hist["t"])
        assert len(t) > 10 and np.all(np.diff(t) > 0) and t[0] >= 0.0   # this flight's rows only, in order
        assert client.post("/api/vehicle/land", headers=auth()).status_code == 200
        _wait(lambda: _telemetry(client).get("fsm_state") == ST_LANDED, what="landed")
        _wait(lambda: client.get("/api/status").json()["recording"] is None, what="the recording closed")
    from sim.readers import read_recording
    r = read_recording(tmp_path / "data" / "recordings" / rec)
    assert r["fsm_state"][-1] == ST_LANDED and r["mocap_z"].max() > 0.3
    from sim.control.gains import GainsConfig
    assert GainsConfig.model_validate_json(r.meta["gains"]).limits.vlimit == 0.45


@pytest.mark.e2e
def test_a_dead_loop_process_is_started_again_and_the_station_says_so(tmp_path, monkeypatch):
    monkeypatch.setattr(loopproc, "RESTART_DELAY_S", 2.0)     # a window to send commands to a dead loop
    with station(tmp_path) as (state, client, h):
        assert client.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h).status_code == 200
        assert client.post("/api/vehicle/takeoff", headers=h).status_code == 200
        _wait(lambda: (_telemetry(client).get("mocap_z") or 0) > 0.2, what="the vehicle climbs")
        first = state.loop_process.pid
        os.kill(first, signal.SIGKILL)
        _wait(lambda: not state.loop_process.alive, 10, "the death is seen")
        # down: red, in words; Land and Abort still answered; the rest refused in words, not a 500
        r = client.get("/health")
        assert r.status_code == 503 and "killed by SIGKILL" in r.json()["error"]
        assert client.post("/api/vehicle/land", headers=auth()).status_code == 200
        assert client.post("/api/vehicle/abort", headers=auth()).status_code == 200
        r = client.post("/api/vehicle/guidance", json={"source": 0}, headers=h)
        assert r.status_code == 503 and "control loop" in r.json()["detail"]
        # started again: on the ground, nothing armed; amber with the time and the cause; in the station's log
        _wait(lambda: client.get("/health").status_code == 200, 60, "the loop process is back")
        health = client.get("/health").json()
        assert health["status"] == "warning" and state.loop_process.pid != first
        assert health["loop_process"]["restarts"] == 1
        assert any("stopped at" in p and "SIGKILL" in p for p in health["problems"])
        events = client.get("/api/events").json()["events"]
        assert any(e["level"] == "error" and "control loop's process stopped" in e["text"] for e in events)
        assert client.get("/api/status").json()["mission"] is None
        r = client.post("/api/vehicle/takeoff", headers=h)
        assert r.status_code == 409                                    # the old flight is gone: arm again
        assert client.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h).status_code == 200


@pytest.mark.e2e
def test_a_full_recordings_folder_is_refused_through_the_loop_process_in_words(tmp_path):
    with station(tmp_path, min_free_bytes=10**17) as (state, client, h):
        r = client.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h)
        assert r.status_code == 507 and "free" in r.json()["detail"]


def test_the_api_process_steps_below_its_loop_thread_without_privileges():
    """Niceness is per thread: every thread but the kept one gets +n (a child process shows it, so this test's
    own process keeps its priority)."""
    code = (
        "import os, threading\n"
        "from backend.deadlines import lower_process_priority\n"
        "ev = threading.Event(); kept = threading.Thread(target=ev.wait); kept.start()\n"
        "print(lower_process_priority(3, keep=(kept.native_id,)))\n"
        "later = []; t = threading.Thread(target=lambda: later.append(os.getpriority(os.PRIO_PROCESS, 0))); t.start(); t.join()\n"
        "print(os.getpriority(os.PRIO_PROCESS, 0), os.getpriority(os.PRIO_PROCESS, kept.native_id), later[0])\n"
        "ev.set()\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    words, nums = out.stdout.strip().splitlines()
    base = os.getpriority(os.PRIO_PROCESS, 0)
    me, kept, later = map(int, nums.split())
    assert "+3" in words and (me, kept, later) == (min(19, base + 3), base, min(19, base + 3))
