"""Memory soak (issue 21): the resident memory of `qball serve` over an idle-and-flying session.

    python bench/bench_soak_rss.py [--minutes 10] [--server-root DIR]

Starts `qball serve` (embedded simulator, real-time loop, no 3D view) on a free loopback port and, for
--minutes, alternates a flight (arm `hover`, take off, fly --flight-s, land) and an idle spell of the same
length, reading the server process's RSS (/proc/PID/statm) every --sample-s.  Prints the samples, the
growth over the run, and the slope of a least-squares line through the samples after the first flight
(start-up, compilation and the first recording's buffers excluded), in MB per hour, with its
extrapolation to 1 and 8 hours.  --server-root runs another checkout's server (main's: the figure
before).  Loopback only; asserts nothing.
"""
from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
TOKEN = "bench-soak-token"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--flight-s", type=float, default=60.0, help="each flight's length (and each idle spell's)")
    ap.add_argument("--sample-s", type=float, default=10.0)
    ap.add_argument("--server-root", type=Path, default=ROOT)
    args = ap.parse_args()
    port = free_port()
    data = Path(tempfile.mkdtemp(prefix="bench-soak-"))
    server = subprocess.Popen([sys.executable, "-m", "backend.cli", "serve", "--no-view", "--port", str(port),
                               "--data-dir", str(data), "--token", TOKEN], cwd=args.server_root,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        c = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60.0)
        end = time.monotonic() + 300
        while time.monotonic() < end:
            try:
                h = c.get("/health")
                if h.status_code == 200 and h.json().get("preparing") is None:   # ready, not still compiling
                    break
            except httpx.HTTPError:
                pass
            time.sleep(0.5)
        h = {"Authorization": f"Bearer {TOKEN}"}
        h["X-Control-Lease"] = c.post("/api/control/acquire", json={"operator": "soak"}, headers=h).json()["lease"]
        t0 = time.monotonic()
        samples: list[tuple[float, float]] = []
        phase_end, flying, first_flight_end = 0.0, False, None
        next_sample = 0.0
        while (now := time.monotonic() - t0) < args.minutes * 60:
            if now >= phase_end:
                if flying:
                    c.post("/api/vehicle/land", headers=h)
                    first_flight_end = first_flight_end or now
                else:
                    c.post("/api/control/heartbeat", headers=h)
                    r = c.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h)
                    if r.status_code == 200:
                        c.post("/api/vehicle/takeoff", headers=h)
                flying = not flying
                phase_end = now + args.flight_s
            if now >= next_sample:
                samples.append((now, rss_mb(server.pid)))
                print(f"{now:7.0f} s  {'flying' if flying else 'idle  '}  RSS {samples[-1][1]:8.1f} MB", flush=True)
                next_sample += args.sample_s
            c.post("/api/control/heartbeat", headers=h)
            time.sleep(1.0)
        t = np.array([s[0] for s in samples])
        m = np.array([s[1] for s in samples])
        keep = t >= (first_flight_end or 0.0)
        slope = np.polyfit(t[keep], m[keep], 1)[0] * 3600 if keep.sum() >= 3 else float("nan")
        print(f"RSS {m[0]:.1f} -> {m[-1]:.1f} MB over {t[-1] / 60:.1f} min; after the first flight "
              f"{slope:+.1f} MB/h (least squares): 1 h {slope:+.0f} MB, 8 h {8 * slope:+.0f} MB extrapolated")
    finally:
        server.terminate()
        try:
            server.wait(20)
        except subprocess.TimeoutExpired:
            server.kill()
    return 0


if __name__ == "__main__":
    sys.exit(main())
