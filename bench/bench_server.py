"""Server benchmark: control-loop timing with N WebSocket clients, and REST latency under a bounded local load.

    python bench/bench_server.py [--clients 20] [--seconds 10] [--requests 2000]

Starts the real app (embedded simulator, real-time 200 Hz loop) on a free loopback port, measures the
loop's tick time and lateness with no clients (baseline), then with N telemetry clients (one of them
never reads: a stalled browser), then REST p50/p99 for GET /api/status and PATCH /api/params while the
clients are connected.  Prints figures; asserts nothing.  Loopback only, bounded in count and time.
"""
from __future__ import annotations

import argparse
import asyncio
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def loop_stats(session, seconds):
    t0 = session.timing.ticks
    session.timing.compute.clear()
    session.timing.late.clear()
    m0 = session.timing.deadline_misses
    time.sleep(seconds)
    st = session.timing.stats()
    st["ticks_in_window"] = session.timing.ticks - t0
    st["misses_in_window"] = session.timing.deadline_misses - m0
    return st


async def ws_clients(url, n, seconds, counts):
    import websockets

    async def reader(i):
        async with websockets.connect(url, max_size=None) as ws:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                await asyncio.wait_for(ws.recv(), 5)
                counts[i] += 1

    async def stalled():
        async with websockets.connect(url, max_size=None):
            await asyncio.sleep(seconds)      # never reads

    await asyncio.gather(*[reader(i) for i in range(n - 1)], stalled())


def rest_latency(base, n, headers):
    import httpx

    out = {}
    with httpx.Client(base_url=base, timeout=10) as c:
        for name, call in (("GET /api/status", lambda: c.get("/api/status")),
                           ("PATCH /api/params", lambda: c.patch("/api/params", json={"limits": {"vlimit": 0.3}},
                                                                 headers=headers))):
            lat = []
            for _ in range(n):
                t0 = time.perf_counter()
                r = call()
                lat.append(time.perf_counter() - t0)
                assert r.status_code == 200, r.text
            lat = np.array(lat) * 1e3
            out[name] = (np.percentile(lat, 50), np.percentile(lat, 99))
    return out


def main():
    import uvicorn

    from backend.app import create_app
    from server_fixtures import auth, control, make_state

    ap = argparse.ArgumentParser()
    ap.add_argument("--clients", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--requests", type=int, default=1000)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="qball-bench-"))
    state = make_state(tmp)
    port = free_port()
    srv = uvicorn.Server(uvicorn.Config(create_app(state), host="127.0.0.1", port=port, log_level="warning"))
    threading.Thread(target=srv.run, daemon=True).start()
    while not srv.started:
        time.sleep(0.05)
    from fastapi.testclient import TestClient
    with TestClient(create_app(state)) as c:
        headers = control(c, "bench")
    base = loop_stats(state.session, a.seconds)
    counts = [0] * a.clients
    th = threading.Thread(target=lambda: asyncio.run(ws_clients(f"ws://127.0.0.1:{port}/ws/telemetry", a.clients,
                                                                 a.seconds + 2, counts)))
    th.start()
    time.sleep(1.0)
    loaded = loop_stats(state.session, a.seconds)
    rest = rest_latency(f"http://127.0.0.1:{port}", a.requests, headers)
    th.join()
    srv.should_exit = True
    state.session.stop()

    print(f"{'control loop (200 Hz target)':44s} {'mean ms':>8s} {'p99 ms':>8s} {'worst ms':>9s} {'late p99':>9s} {'misses':>7s}")
    for name, s in (("no clients (baseline)", base), (f"{a.clients} WebSocket clients (1 stalled)", loaded)):
        print(f"{name:44s} {s['tick_mean_ms']:8.3f} {s['tick_p99_ms']:8.3f} {s['tick_worst_ms']:9.3f} "
              f"{s['lateness_p99_ms']:9.3f} {s['misses_in_window']:7d}")
    rate = loaded["ticks_in_window"] / a.seconds
    print(f"loop rate with clients: {rate:.1f} Hz (baseline {base['ticks_in_window'] / a.seconds:.1f} Hz)")
    live = [c for c in counts[:-1]]
    print(f"telemetry frames per reading client over {a.seconds + 2:.0f} s: min {min(live)}, "
          f"median {int(np.median(live))} ({np.median(live) / (a.seconds + 2):.1f} Hz)")
    print(f"{'REST under load':44s} {'p50 ms':>8s} {'p99 ms':>8s}")
    for k, (p50, p99) in rest.items():
        print(f"{k:44s} {p50:8.2f} {p99:8.2f}")


if __name__ == "__main__":
    main()
