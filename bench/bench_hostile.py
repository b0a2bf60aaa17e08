"""Hostile-input benchmark (issue 14): the 200 Hz loop's deadline misses while each hostile case runs.

    python bench/bench_hostile.py [--seconds 3] [--repeat 20]
    python bench/bench_hostile.py --land [--heavy 50] [--recording-min 5] [--seconds 60] [--server-root DIR]

`--land` (issue 21): Land's response time under hostile load.  A recording of --recording-min minutes
(a seeded simulated flight) is put in the data folder; then --heavy heavy requests at once (three in
five recording plots with distinct point counts, so no cache answers them, one in five MCAP exports,
one in five CSV downloads, all with the token) and one 12 KB YAML mission with ~1000 errors
(tests/hostile_cases.py); meanwhile Land is sent every 50 ms and its response time measured, against one
loop tick's budget (5 ms at 200 Hz), for at most --seconds (a Land not answered by then counts as that
long).  --server-root runs another checkout's server (e.g. main's, for the figure before a change).

Starts `qball serve` (embedded simulator, real-time loop, no 3D view) as its own process on a free
loopback port, then for each case of tests/hostile_cases.py sends it repeatedly (at most --repeat
times, for at most --seconds) from this process, and reads the loop's cumulative tick and
deadline-miss counters from /health before and after.  A diagnosis job started by a case (the gzip
bomb) is waited for inside its window.  Prints one line per case and the total; the station issue's
budget is at most 0.1 % deadline misses.  Loopback only, bounded in count and time; asserts nothing.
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

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from hostile_cases import BENCH_EXTRA, CASES  # noqa: E402

TOKEN = "bench-hostile-token"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def loop(c: httpx.Client) -> dict:
    return c.get("/health").json()["loop"]


def write_flight(path: Path, minutes: float) -> None:
    """A seeded simulated hover of `minutes` as a recording (the server's columns)."""
    from sim.flight import Flight
    from sim.guidance.waypoints import Waypoint
    from sim.recording import Recording, write_recording
    f = Flight(waypoints=[Waypoint(0, 0, 0.5, 0, 1e6)], seed=5)
    f.set_input("throttle", 0.6)
    log = f.run(minutes * 60.0)
    write_recording(path, Recording({c: log[:, i] for i, c in enumerate(f.columns)}, {"mission": "hover", "source": "sim"}))


def land_under_load(c: httpx.Client, base: str, auth: dict, args) -> None:
    import threading

    from hostile_cases import YAML, many_errors_yaml
    name = "20240101-000000_long.csv"
    statuses: dict[str, list] = {"plot": [], "mcap": [], "csv": [], "yaml": []}
    clients = []

    def heavy(kind: str, k: int):
        hc = httpx.Client(base_url=base, timeout=args.seconds)
        clients.append(hc)
        try:
            if kind == "plot":
                r = hc.get(f"/api/recordings/{name}/plot", params={"points": 100 + k}, headers=auth)
            elif kind == "mcap":
                r = hc.get(f"/api/recordings/{name}/mcap", params={"rate_hz": 50 + k}, headers=auth)
            elif kind == "csv":
                r = hc.get(f"/api/recordings/{name}", headers=auth)
            else:
                r = hc.post("/api/missions", content=many_errors_yaml(12_000), headers={**auth, **YAML})
            statuses[kind].append(str(r.status_code))
            if r.status_code not in (200, 503) and kind != "yaml":
                print(f"  {kind} answered {r.status_code}: {r.text[:200]}")
        except httpx.HTTPError as e:
            statuses[kind].append(type(e).__name__)
        finally:
            hc.close()

    kinds = ["plot", "plot", "plot", "mcap", "csv"]
    idle, idle_server = [], []
    for _ in range(40):
        s0 = time.perf_counter()
        timing = c.post("/api/vehicle/land", headers=auth).headers.get("server-timing", "")
        idle.append(1e3 * (time.perf_counter() - s0))
        if "dur=" in timing:
            idle_server.append(float(timing.split("dur=")[1]))
        time.sleep(0.02)
    print(f"  Land idle: median {sorted(idle)[20]:.1f} ms, max {max(idle):.1f} ms (40 sent)"
          + (f"; in the server median {sorted(idle_server)[len(idle_server) // 2]:.1f} ms" if idle_server else ""))
    a = loop(c)
    t0 = time.monotonic()
    threads = [threading.Thread(target=heavy, args=(kinds[k % 5], k), daemon=True) for k in range(args.heavy)]
    threads.append(threading.Thread(target=heavy, args=("yaml", 0), daemon=True))
    for t in threads:
        t.start()
    land = httpx.Client(base_url=base, timeout=args.seconds)
    times, failed, server_ms = [], 0, []
    while time.monotonic() - t0 < args.seconds and (any(t.is_alive() for t in threads) or len(times) < 20):
        s0 = time.perf_counter()
        try:
            r = land.post("/api/vehicle/land", headers=auth)
            ok = r.status_code == 200
            timing = r.headers.get("server-timing", "")
            if "dur=" in timing:
                server_ms.append(float(timing.split("dur=")[1]))
        except httpx.HTTPError:
            ok = False
        dt = time.perf_counter() - s0
        times.append(dt)
        failed += not ok
        time.sleep(max(0.0, 0.05 - dt))
    for hc in clients:                     # what is still running is abandoned (its client leaves)
        hc.close()
    import statistics
    ms = sorted(1e3 * t for t in times)
    p99 = ms[min(len(ms) - 1, int(0.99 * len(ms)))]
    print(f"Land under {args.heavy} heavy requests + a 12 KB hostile YAML ({args.recording_min:g} min recording), "
          f"{time.monotonic() - t0:.1f} s window:")
    print(f"  Land: {len(ms)} sent, {failed} not answered 200; median {statistics.median(ms):.1f} ms, p99 {p99:.1f} ms, "
          f"max {ms[-1]:.1f} ms; within one tick (5 ms): {sum(t <= 5.0 for t in ms)} of {len(ms)}")
    if server_ms:
        sm = sorted(server_ms)
        print(f"  Land in the server (safety lane + the loop taking it, Server-Timing): median "
              f"{statistics.median(sm):.1f} ms, p99 {sm[min(len(sm) - 1, int(0.99 * len(sm)))]:.1f} ms, "
              f"max {sm[-1]:.1f} ms; within one tick: {sum(t <= 5.0 for t in sm)} of {len(sm)}")
    for kind, st in statuses.items():
        counts = {x: st.count(x) for x in sorted(set(st))}
        print(f"  {kind:5s} answered: {counts or 'none yet'}")
    try:
        b = httpx.get(f"{base}/health", timeout=300).json()["loop"]      # a blocked server answers late
    except httpx.HTTPError as e:
        print(f"  loop: /health not answered ({type(e).__name__})")
        return
    ticks, miss = b["ticks"] - a["ticks"], b["deadline_misses"] - a["deadline_misses"]
    print(f"  loop: {ticks} ticks, {miss} deadline misses ({100 * miss / max(ticks, 1):.3f} %) "
          f"from the start of the load to the answer of /health after it")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=None, help="longest window per case (3; --land: 60)")
    ap.add_argument("--repeat", type=int, default=20, help="most requests per case")
    ap.add_argument("--land", action="store_true", help="Land's response time under heavy requests (issue 21)")
    ap.add_argument("--heavy", type=int, default=50, help="--land: heavy requests sent at once")
    ap.add_argument("--recording-min", type=float, default=5.0, help="--land: the recording's length, minutes")
    ap.add_argument("--server-root", type=Path, default=ROOT, help="the checkout whose server runs")
    args = ap.parse_args()
    args.seconds = args.seconds or (60.0 if args.land else 3.0)
    port = free_port()
    data = Path(tempfile.mkdtemp(prefix="bench-hostile-"))
    if args.land:
        (data / "recordings").mkdir()
        write_flight(data / "recordings" / "20240101-000000_long.csv", args.recording_min)
    server = subprocess.Popen([sys.executable, "-m", "backend.cli", "serve", "--no-view", "--port", str(port),
                               "--data-dir", str(data), "--token", TOKEN], cwd=args.server_root,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env={**os.environ})
    try:
        c = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=60.0)
        deadline = time.monotonic() + 300
        while True:
            try:
                h = c.get("/health")
                if h.status_code == 200 and h.json().get("preparing") is None:   # ready, not still compiling
                    break
            except httpx.HTTPError:
                pass
            if time.monotonic() > deadline or server.poll() is not None:
                print("server did not start:", server.stderr.read().decode()[-2000:] if server.poll() else "")
                return 1
            time.sleep(0.2)
        auth = {"Authorization": f"Bearer {TOKEN}"}
        lease = c.post("/api/control/acquire", json={"operator": "bench"}, headers=auth).json()["lease"]
        ctl = {**auth, "X-Control-Lease": lease}
        time.sleep(2.0)                                     # past start-up
        if args.land:
            land_under_load(c, f"http://127.0.0.1:{port}", auth, args)
            return 0
        total_ticks = total_miss = 0
        rows = [("idle", None)] + [(n, CASES[n][0]) for n in sorted(CASES)] + sorted(BENCH_EXTRA.items())
        print(f"{'case':28s} {'requests':>8s} {'status':>6s} {'ticks':>6s} {'misses':>6s} {'miss %':>7s} "
              f"{'late p99 ms':>11s} {'worst tick ms':>13s}")
        for name, case in rows:
            a = loop(c)
            end = time.monotonic() + args.seconds
            n, status, jobs = 0, "-", []
            while time.monotonic() < end and n < (args.repeat if case else 10**9):
                if case is None:
                    time.sleep(0.1)
                    continue
                r = case(c, auth, ctl)
                n, status = n + 1, str(r.status_code)
                if r.status_code == 202 and "job" in r.json():
                    jobs.append(r.json()["job"])
            for j in jobs:                                  # the job's work counts in this window
                jend = time.monotonic() + 120
                while c.get(f"/api/diagnose/{j}").json()["status"] in ("queued", "running") and time.monotonic() < jend:
                    time.sleep(0.2)
            b = loop(c)
            ticks, miss = b["ticks"] - a["ticks"], b["deadline_misses"] - a["deadline_misses"]
            total_ticks += ticks
            total_miss += miss
            print(f"{name:28s} {n:8d} {status:>6s} {ticks:6d} {miss:6d} {100 * miss / max(ticks, 1):7.3f} "
                  f"{b['lateness_p99_ms']:11.2f} {b['tick_worst_ms']:13.2f}")
        print(f"{'total':28s} {'':8s} {'':>6s} {total_ticks:6d} {total_miss:6d} "
              f"{100 * total_miss / max(total_ticks, 1):7.3f}   (budget 0.1 %)")
    finally:
        server.terminate()
        try:
            server.wait(10)
        except subprocess.TimeoutExpired:
            server.kill()
    return 0


if __name__ == "__main__":
    sys.exit(main())
