"""Killing `qball serve` mid-flight loses at most the last second of the recording, and the file still reads."""
import os
import signal
import socket
import subprocess
import sys
import time

import httpx
import pytest

from sim.readers import read_recording

pytestmark = pytest.mark.e2e       # `qball serve` as a process, killed

TOKEN = "kill-test-token"


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(data_dir, wait_s: float, *extra: str, stderr=subprocess.DEVNULL, own_group: bool = False):
    """`qball serve` as a subprocess on a free port; (process, base URL) once /health answers ready, or after wait_s.
    own_group: in a process group of its own, as a terminal's foreground job (Ctrl-C reaches all of it)."""
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "backend.cli", "serve", "--no-view", "--port", str(port),
                             "--data-dir", str(data_dir), "--token", TOKEN, *extra],
                            stdout=subprocess.DEVNULL, stderr=stderr, start_new_session=own_group)
    base = f"http://127.0.0.1:{port}"
    end = time.monotonic() + wait_s
    while time.monotonic() < end:
        try:
            r = httpx.get(base + "/health", timeout=1)
            if r.status_code == 200 and r.json().get("preparing") is None:   # a first run answers while it compiles
                break
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    return proc, base


def test_kill_9_loses_at_most_one_second(tmp_path):
    proc, base = _serve(tmp_path, 60)
    try:
        h = {"Authorization": f"Bearer {TOKEN}"}
        h["X-Control-Lease"] = httpx.post(base + "/api/control/acquire", json={"operator": "k"}, headers=h).json()["lease"]
        name = httpx.post(base + "/api/vehicle/arm", json={"mission": "hover"}, headers=h).json()["recording"]
        httpx.post(base + "/api/vehicle/takeoff", headers=h)
        time.sleep(6.0)
        t_flight = httpx.get(base + "/api/status").json()["telemetry"]["t"]
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    rec = read_recording(tmp_path / "recordings" / name)
    assert rec["t"][-1] >= t_flight - 1.0 - 0.2       # at most the last second (+ the status request's age)
    assert rec["throttle_stick"].max() > 0.1          # the take-off is in the file


def test_a_loop_process_whose_server_is_killed_lands_its_vehicle_then_exits(tmp_path):
    """kill -9 of `qball serve` mid-flight: its loop process (backend/loopproc.py) sees its command socket close,
    lands the vehicle, writes the whole recording and exits."""
    from sim.guidance.waypoints import LAND_REASONS, ST_LANDED
    proc, base = _serve(tmp_path, 60, "--speed", "2")
    loop = None
    try:
        h = {"Authorization": f"Bearer {TOKEN}"}
        h["X-Control-Lease"] = httpx.post(base + "/api/control/acquire", json={"operator": "k"}, headers=h).json()["lease"]
        name = httpx.post(base + "/api/vehicle/arm", json={"mission": "hover"}, headers=h).json()["recording"]
        httpx.post(base + "/api/vehicle/takeoff", headers=h)
        end = time.monotonic() + 60
        while (httpx.get(base + "/api/status").json()["telemetry"].get("mocap_z") or 0) < 0.3:
            assert time.monotonic() < end, "the vehicle did not climb"
            time.sleep(0.1)
        loop = httpx.get(base + "/health").json()["loop_process"]["pid"]
        assert "backend.loopproc" in _cmdline(loop)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
    end = time.monotonic() + 40
    while loop is not None and _alive(loop) and time.monotonic() < end:
        time.sleep(0.2)
    assert not _alive(loop), "the orphaned loop process is still running"
    rec = read_recording(tmp_path / "recordings" / name)
    assert rec["fsm_state"][-1] == ST_LANDED and rec["mocap_z"].max() > 0.3
    assert LAND_REASONS[int(rec["land_reason"][-1])] == "land_command"      # landed as by the Land button


# ---------------------------------------------------------------- no orphans (issue 21, item 5)
def _descendants(pid: int) -> list[int]:
    kids: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            kids.setdefault(ppid, []).append(int(d))
    out, todo = [], [pid]
    while todo:
        for c in kids.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return out


def _parent(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return int(f.read().rsplit(")", 1)[1].split()[1])
    except (OSError, ValueError, IndexError):
        return -1


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline") as f:
            return f.read().replace("\0", " ")
    except OSError:
        return ""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL], ids=["SIGTERM", "SIGINT", "SIGKILL"])
def test_no_worker_outlives_the_server(tmp_path, sig):
    """The forkserver, the analysis workers, the job manager, the loop process and its re-planner all go with the
    server."""
    from sim.mission import load_waypoint_mission
    from sim.scenario import fly_mission

    (tmp_path / "recordings").mkdir()       # long enough to diagnose (at least 10 s): the job must be running
    fly_mission(load_waypoint_mission("hover"), seed=3, duration_s=20.0,
                out_csv=tmp_path / "recordings" / "20240101-000000_hover.csv")
    proc, base = _serve(tmp_path, 120)
    family: list[int] = []
    try:
        h = {"Authorization": f"Bearer {TOKEN}"}
        assert httpx.get(base + "/api/dop/map", params={"n": 10}, timeout=120).status_code == 200     # a pool worker
        h["X-Control-Lease"] = httpx.post(base + "/api/control/acquire", json={"operator": "k"}, headers=h).json()["lease"]
        # an IDVD mission: planned in the pool, and the re-planner (a process of its own) started
        assert httpx.post(base + "/api/vehicle/arm", json={"mission": "idvd_obstacle"}, headers=h,
                          timeout=120).status_code == 200
        # a diagnosis: the job manager (progress and cancel) and a worker
        assert httpx.post(base + "/api/diagnose", params={"recording": "20240101-000000_hover.csv"}, headers=h,
                          timeout=60).status_code == 202
        end = time.monotonic() + 60
        while time.monotonic() < end:
            family = _descendants(proc.pid)
            # the forkservers are the server's child and the loop process's (backend/loopproc.py: the re-planner
            # runs beside the loops); what they fork carries their command line too
            loops = [p for p in family if "backend.loopproc" in _cmdline(p) and _parent(p) == proc.pid]
            servers = [p for p in family if "multiprocessing.forkserver" in _cmdline(p)
                       and _parent(p) in [proc.pid, *loops]]
            forked = [p for s in servers for p in _descendants(s)]
            if loops and len(forked) >= 3:      # worker(s), manager; re-planner: forked by the forkservers
                break
            time.sleep(0.2)
        assert loops and servers and len(forked) >= 3, [(p, _cmdline(p)[:80]) for p in family]
        os.kill(proc.pid, sig)
        proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    end = time.monotonic() + 30
    while time.monotonic() < end and any(_alive(p) for p in family):
        time.sleep(0.2)
    left = [(p, _cmdline(p)[:100]) for p in family if _alive(p)]
    for p, _ in left:
        os.kill(p, signal.SIGKILL)
    assert not left


def test_ctrl_c_stops_the_station_in_words_with_its_workers_busy(tmp_path):
    """Ctrl-C in the terminal reaches the server's whole process group, workers included: they leave the
    stopping to the server (backend/workers.py ignore_interrupt), so a diagnosis running at that moment prints
    no traceback, and nothing of the family stays."""
    from sim.mission import load_waypoint_mission
    from sim.scenario import fly_mission

    (tmp_path / "recordings").mkdir()       # long enough to diagnose (at least 10 s): the job must be running
    fly_mission(load_waypoint_mission("hover"), seed=3, duration_s=20.0,
                out_csv=tmp_path / "recordings" / "20240101-000000_hover.csv")
    err = open(tmp_path / "stderr.txt", "w")
    proc, base = _serve(tmp_path, 120, stderr=err, own_group=True)
    family: list[int] = []
    try:
        h = {"Authorization": f"Bearer {TOKEN}"}
        h["X-Control-Lease"] = httpx.post(base + "/api/control/acquire", json={"operator": "k"}, headers=h).json()["lease"]
        r = httpx.post(base + "/api/diagnose", params={"recording": "20240101-000000_hover.csv"}, headers=h, timeout=60)
        assert r.status_code == 202, r.text
        job = r.json()["job"]
        end = time.monotonic() + 60
        while True:                                    # the worker has started the job: it is busy now
            st = httpx.get(base + f"/api/diagnose/{job}", headers=h, timeout=10).json()
            if st["status"] == "running" and st["progress"] > 0:
                break
            assert st["status"] in ("queued", "running") and time.monotonic() < end, st
            time.sleep(0.1)
        family = _descendants(proc.pid)
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        err.close()
    text = (tmp_path / "stderr.txt").read_text()
    assert "Traceback" not in text and "KeyboardInterrupt" not in text, text[-3000:]
    end = time.monotonic() + 30
    while time.monotonic() < end and any(_alive(p) for p in family):
        time.sleep(0.2)
    assert not [p for p in family if _alive(p)]
