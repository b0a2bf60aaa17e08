"""Killing `qball serve` mid-flight loses at most the last second of the recording, and the file still reads."""
import os
import signal
import socket
import subprocess
import sys
import time

import httpx
import pytest

from sim.recording import read_recording

pytestmark = pytest.mark.e2e       # `qball serve` as a process, killed

TOKEN = "kill-test-token"


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_kill_9_loses_at_most_one_second(tmp_path):
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "backend.cli", "serve", "--no-view", "--port", str(port),
                             "--data-dir", str(tmp_path), "--token", TOKEN],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        base = f"http://127.0.0.1:{port}"
        end = time.monotonic() + 60
        while time.monotonic() < end:
            try:
                if httpx.get(base + "/health", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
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
