"""Server benchmark: the 200 Hz loop flying an armed mission, recording, under the load of real use.

    python bench/bench_server.py [--seconds 30] [--clients 100] [--stalled 30] [--diagnosis-jobs 2]
                                 [--soak-s 600] [--embedded] [--in-process] [--normal-user] [--schemathesis]

The station (`qball serve --vehicle-kind qball --link ...`, the layout's own 200 ms watchdog) flies `qball emulate`
over loopback TCP, as in the lab; --embedded flies the embedded simulator instead.  A long waypoint mission is
armed and flown with its recording open.  Phase 1 (baseline): nothing else.  Phase 2 (loaded): --diagnosis-jobs
diagnosis jobs kept running (resubmitted as each finishes), --clients telemetry WebSocket clients of which
--stalled never read, and REST requests.  Printed per phase: the loop's deadline-miss fraction, tick and
lateness p99, the reading clients' frame rates, link watchdog trips, and whether the vehicle was still flying.
--soak-s runs the loaded phase that long (the issue's 10 minute soak: --soak-s 600).  Asserts nothing;
loopback only, bounded in count and time.

The loops run as `qball serve` runs them, in the loop process (backend/loopproc.py); --in-process keeps them in
the server's process (as before it).  --normal-user: the loops at normal priority (`loop_realtime_priority:
null`, as for a user without CAP_SYS_NICE).  --schemathesis: schemathesis fuzzes the OpenAPI without the token
through the loaded phase (a 401 for every command: load, not a flight change).
"""
from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

FLYING = (1, 2, 3, 4)        # take-off .. continuous hover
GC_PAUSES: list[float] = []  # the server process's garbage-collection pauses, s


def _watch_gc():
    start = [0.0]

    def cb(phase, info):
        if phase == "start":
            start[0] = time.perf_counter()
        else:
            GC_PAUSES.append(time.perf_counter() - start[0])

    import gc
    gc.callbacks.append(cb)


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def square_mission(seconds: float) -> dict:
    """A 1 m square at 1 m, 5 s at each corner, repeated to last `seconds` (no landing at the end)."""
    corners = [(0.0, 0.0), (1.0, 0.0), (1.0, -1.0), (0.0, -1.0)]
    n = max(4, int(seconds / 8.0) + 8)
    wps = [{"x_m": corners[i % 4][0], "y_m": corners[i % 4][1], "height_m": 1.0, "wait_s": 5.0} for i in range(n)]
    return {"name": "bench_square", "kind": "waypoints", "duration_s": min(3600.0, seconds + 120), "land_at_end": False,
            "waypoints": wps}


def loop_window(session, seconds, link_events):
    """The loop's ticks, misses and lateness over `seconds`, from its timing statistics (`LoopTiming.stats()`: in
    this process, or the loop process's as its status carries them), sampled every second: their windows are 2000
    ticks (10 s)."""
    first = session.timing.stats()
    e0 = link_events()
    gc0 = len(GC_PAUSES)
    late_p99, late_max, tick_p99 = [], [], []
    end = time.monotonic() + seconds
    states = set()
    while time.monotonic() < end:
        time.sleep(min(1.0, max(0.0, end - time.monotonic())))
        st = session.timing.stats()
        late_p99.append(st.get("lateness_p99_ms", 0.0))
        late_max.append(st.get("lateness_worst_ms", 0.0))
        tick_p99.append(st.get("tick_p99_ms", 0.0))
        snap = session.snapshot() or {}
        states.add((snap.get("fsm_state_name") or "") + (f" ({snap['land_reason_name']})" if snap.get("land_reason_name") else ""))
    st = session.timing.stats()
    ticks = st["ticks"] - first["ticks"]
    skipped = st["skipped_ticks"] - first["skipped_ticks"]
    misses = st["deadline_misses"] - first["deadline_misses"]
    gcp = np.array(GC_PAUSES[gc0:]) if len(GC_PAUSES) > gc0 else np.zeros(1)
    # the periods the loop dropped after a stall are deadlines missed too
    return {"ticks": ticks, "skipped": skipped, "misses": misses, "miss_fraction": misses / max(ticks + skipped, 1),
            "late_max_ms": max(late_max, default=0.0), "gc_max_ms": float(gcp.max() * 1e3),
            "gc_n": len(GC_PAUSES) - gc0, "tick_p99_ms": max(tick_p99, default=0.0),
            "late_p99_ms": max(late_p99, default=0.0),
            "watchdog_trips": link_events() - e0, "states": sorted(s for s in states if s)}


def _niced(nice: int):
    """preexec_fn of a load process standing in for another machine (a browser, a fuzzer): at this niceness."""
    return (lambda: os.nice(nice)) if nice else None


def fuzz_forever(base_url: str, stop: threading.Event, runs: list, nice: int = 0) -> None:
    """schemathesis over the OpenAPI without the token, run after run, until stop is set."""
    exe = Path(sys.executable).with_name("schemathesis")
    seed = 0
    while not stop.is_set():
        proc = subprocess.Popen([str(exe), "run", f"{base_url}/openapi.json", "--checks", "not_a_server_error",
                                 "--max-examples", "20", "--seed", str(seed), "--no-color", "--request-timeout", "10"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, preexec_fn=_niced(nice))
        while proc.poll() is None and not stop.is_set():
            stop.wait(0.5)
        if proc.poll() is None:
            proc.terminate()
            proc.wait(10)
        runs.append(proc.returncode)
        seed += 1


async def ws_clients(url, n, stalled, seconds, counts):
    """n clients of the telemetry WebSocket `url` (several, comma-separated: the clients take them in turn), of
    which `stalled` never read; counts[i]: frames the i-th reading client got."""
    import websockets
    urls = url.split(",")

    async def reader(i):
        async with websockets.connect(urls[i % len(urls)], max_size=None) as ws:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                await asyncio.wait_for(ws.recv(), 5)
                counts[i] += 1

    async def never_reads():
        try:
            async with websockets.connect(url, max_size=None, max_queue=1):
                await asyncio.sleep(seconds)
        except Exception:  # noqa: BLE001 - the server drops it; that is the point
            pass

    await asyncio.gather(*[reader(i) for i in range(n - stalled)], *[never_reads() for _ in range(stalled)],
                         return_exceptions=True)


def keep_diagnosing(client, headers, recording, jobs, stop, done):
    """Keep `jobs` diagnosis jobs running until stop is set; counts finished ones in done[0]."""
    active: list[str] = []
    while not stop.is_set():
        for j in list(active):
            st = client.get(f"/api/diagnose/{j}").json()["status"]
            if st not in ("queued", "running"):
                active.remove(j)
                done[0] += 1
        while len(active) < jobs and not stop.is_set():
            r = client.post("/api/diagnose", params={"recording": recording}, headers=headers)
            if r.status_code != 202:
                break                            # the rate limit: try again in a while
            active.append(r.json()["job"])
        stop.wait(1.0)
    for j in active:
        client.delete(f"/api/diagnose/{j}", headers=headers)


def write_flight_to_diagnose(rec_dir: Path) -> str:
    """A 30 s simulated hover in the recordings folder (what the diagnosis jobs chew on)."""
    from sim.flight import Flight
    from sim.guidance.waypoints import Waypoint
    from sim.recording import Recording, write_recording

    f = Flight(waypoints=[Waypoint(0.0, 0.0, 0.8, 0.0, 60.0)], seed=4)
    f.set_input("throttle", 0.6)
    log = f.run(30.0)
    name = "00000000-000000_bench_hover.csv.gz"
    rec_dir.mkdir(parents=True, exist_ok=True)
    write_recording(rec_dir / name, Recording.from_array(f.columns, log, {"vehicle": "qball_x4", "source": "sim"}))
    return name


def build_station(a, tmp: Path):
    from backend.commands.serve import build
    from server_fixtures import TOKEN

    emu = None
    if a.embedded:
        link = None
    else:
        link = f"tcpip://127.0.0.1:{free_port()}"
    settings = None
    if a.normal_user or a.api_nice is not None:
        import yaml
        from sim.config import CONFIG_DIR
        doc = yaml.safe_load((CONFIG_DIR / "server.yaml").read_text())
        if a.normal_user:
            doc["loop_realtime_priority"] = None
        if a.api_nice is not None:
            doc["api_nice"] = a.api_nice
        settings = tmp / "server.yaml"
        settings.write_text(yaml.safe_dump(doc))
    args = argparse.Namespace(settings=settings, host=None, port=None, viser_port=None, data_dir=tmp / "data",
                              token=TOKEN, config=None, seed=0, speed=1.0, vehicle="qball" if link else None,
                              vehicle_file=None, link=link, link_role="server", link_layout=None, link_peer=None)
    state, app = build(args, loop_process=not a.in_process)
    from backend import deadlines, workers
    deadlines.apply_settings(state)          # as `qball serve` runs: real-time loop, paced collections
    if state.loop_process is not None:       # ... and the API's threads below the loop process
        print(deadlines.lower_process_priority(state.settings.api_nice, keep=(state.loop_process.supervisor_tid,)))
    workers.start()
    state.session.start()
    if link:
        emu = subprocess.Popen([sys.executable, "-m", "backend.cli", "emulate", "--connect", link, "--seed", "3",
                                "--status-every", "0"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return state, app, emu


def main():
    import httpx
    import uvicorn

    from server_fixtures import auth

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=30.0, help="length of each phase, s")
    ap.add_argument("--soak-s", type=float, default=None, help="length of the loaded phase (a soak), s")
    ap.add_argument("--clients", type=int, default=100, help="telemetry WebSocket clients in the loaded phase")
    ap.add_argument("--stalled", type=int, default=30, help="of them, clients that never read")
    ap.add_argument("--diagnosis-jobs", type=int, default=2, help="diagnosis jobs kept running in the loaded phase")
    ap.add_argument("--embedded", action="store_true", help="fly the embedded simulator instead of the emulator link")
    ap.add_argument("--in-process", action="store_true", help="the loops in the server's process (not qball serve's way)")
    ap.add_argument("--normal-user", action="store_true", help="the loops at normal priority (no SCHED_FIFO)")
    ap.add_argument("--schemathesis", action="store_true", help="schemathesis fuzzing the API in the loaded phase")
    ap.add_argument("--api-nice", type=int, default=None, help="the API process's niceness (default: the settings')")
    ap.add_argument("--load-nice", type=int, default=0, help="the clients' and schemathesis' processes at this "
                    "niceness: they stand for other machines (browsers, a fuzzer), not for the station's CPU")
    ap.add_argument("--clients-of", metavar="URL", help=argparse.SUPPRESS)      # the client process (internal)
    a = ap.parse_args()
    if a.clients_of:
        counts = [0] * (a.clients - a.stalled)
        asyncio.run(ws_clients(a.clients_of, a.clients, a.stalled, a.seconds, counts))
        print(json.dumps(counts))
        return
    loaded_s = a.soak_s or a.seconds
    _watch_gc()
    tmp = Path(tempfile.mkdtemp(prefix="qball-bench-"))
    t_build = time.perf_counter()
    state, app, emu = build_station(a, tmp)
    port = free_port()
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    threading.Thread(target=srv.run, daemon=True).start()
    while not srv.started:
        time.sleep(0.05)
    base_url = f"http://127.0.0.1:{port}"
    c = httpx.Client(base_url=base_url, timeout=30)
    print(f"station up in {time.perf_counter() - t_build:.1f} s (compile and start, not measured below); "
          f"vehicle: {state.session.kind}")

    def link_events():
        snap = state.session.snapshot() or {}
        return int((snap.get("link") or {}).get("link_lost_events", 0))

    try:
        if emu is not None:
            end = time.monotonic() + 60
            while not ((state.session.snapshot() or {}).get("link") or {}).get("link_ok") and time.monotonic() < end:
                time.sleep(0.2)
        h = auth(c.post("/api/control/acquire", json={"operator": "bench"}, headers=auth()).json()["lease"])
        mission = square_mission(2 * a.seconds + loaded_s + 60)
        r = c.post("/api/missions", json=mission, headers=auth())
        assert r.status_code == 201, r.text
        r = c.post("/api/vehicle/arm", json={"mission": mission["name"]}, headers=h)
        assert r.status_code == 200, r.text
        c.post("/api/vehicle/takeoff", headers=h)
        end = time.monotonic() + 60
        while (state.session.snapshot() or {}).get("fsm_state") not in (2, 3) and time.monotonic() < end:
            time.sleep(0.2)
        diag_rec = write_flight_to_diagnose(state.recordings_dir)
        print(f"flying {mission['name']} ({len(mission['waypoints'])} waypoints) with recording "
              f"{state.session.recording_name}")
        base = loop_window(state.session, a.seconds, link_events)

        stop, done = threading.Event(), [0]
        diag = threading.Thread(target=keep_diagnosing, args=(httpx.Client(base_url=base_url, timeout=30), h, diag_rec,
                                                              a.diagnosis_jobs, stop, done))
        diag.start()
        ws_s = loaded_s + 4
        # the clients run in their own process, as browsers would: parsing 3500 frames/s here would compete
        # with the loop for this process's GIL and measure the benchmark, not the station
        ws = subprocess.Popen([sys.executable, __file__, "--clients-of", f"ws://127.0.0.1:{port}/ws/telemetry",
                               "--clients", str(a.clients), "--stalled", str(a.stalled), "--seconds", str(ws_s)],
                              stdout=subprocess.PIPE, text=True, preexec_fn=_niced(a.load_nice))
        time.sleep(2.0)
        lat = []
        rest_stop = threading.Event()

        def rest():
            while not rest_stop.is_set():
                t0 = time.perf_counter()
                c.get("/api/status")
                lat.append(time.perf_counter() - t0)
                rest_stop.wait(0.2)
        rt = threading.Thread(target=rest)
        rt.start()
        fuzz_runs: list = []
        fuzz = threading.Thread(target=fuzz_forever, args=(base_url, rest_stop, fuzz_runs, a.load_nice)) \
            if a.schemathesis else None
        if fuzz:
            fuzz.start()
        loaded = loop_window(state.session, loaded_s, link_events)
        rest_stop.set()
        if fuzz:
            fuzz.join()
        stop.set()
        out, _ = ws.communicate(timeout=ws_s + 60)
        counts = json.loads(out.strip().splitlines()[-1])
        diag.join()
        rt.join()
        flying = (state.session.snapshot() or {}).get("fsm_state") in FLYING
    finally:
        srv.should_exit = True
        state.session.stop()
        if emu is not None:
            emu.terminate()
            emu.wait(10)
        from backend import workers
        workers.shutdown()

    print(f"\n{'phase':52s} {'ticks':>7s} {'skipped':>7s} {'misses':>7s} {'miss %':>7s} {'tick p99':>9s} "
          f"{'late p99':>9s} {'late max':>9s} {'gc max':>8s} {'wd trips':>8s}")
    for name, s in (("armed mission + recording (baseline)", base),
                    (f"+ {a.diagnosis_jobs} diagnosis jobs, {a.clients} clients ({a.stalled} never read)", loaded)):
        print(f"{name:52s} {s['ticks']:7d} {s['skipped']:7d} {s['misses']:7d} {100 * s['miss_fraction']:7.3f} "
              f"{s['tick_p99_ms']:7.3f}ms {s['late_p99_ms']:7.2f}ms {s['late_max_ms']:7.1f}ms {s['gc_max_ms']:6.1f}ms "
              f"{s['watchdog_trips']:8d}")
    if base["misses"]:
        print(f"miss fraction loaded / baseline: {loaded['miss_fraction'] / base['miss_fraction']:.2f}")
    rates = np.array(counts) / ws_s
    print(f"reading clients ({len(counts)}): frames/s min {rates.min():.1f}, median {np.median(rates):.1f}, "
          f"max {rates.max():.1f} (telemetry_rate_hz {state.settings.telemetry_rate_hz:g})")
    hubs = [hb for per_loop in state.extras.get("telemetry_hubs", {}).values() for hb in per_loop.values()]
    if hubs:
        print(f"telemetry frames encoded: {sum(hb.encoded for hb in hubs)} (once per frame for all clients)")
    print(f"loops: {'in the server process' if a.in_process else 'in the loop process'}; loop thread priority: "
          f"{state.session.priority}")
    if a.schemathesis:
        print(f"schemathesis runs in the loaded phase: {len(fuzz_runs)} (exit codes {sorted(set(fuzz_runs))})")
    print(f"diagnosis jobs finished in the loaded phase: {done[0]}")
    from backend import deadlines
    print(f"garbage collections in the server process: {base['gc_n']} baseline, {loaded['gc_n']} loaded; full ones "
          f"paced between ticks: {getattr(state.session, 'collector', None) or deadlines.stats()}")
    if lat:
        print(f"GET /api/status under load: p50 {np.percentile(lat, 50) * 1e3:.1f} ms, p99 {np.percentile(lat, 99) * 1e3:.1f} ms")
    print(f"states seen: baseline {base['states']}, loaded {loaded['states']}; still flying at the end: {flying}")


if __name__ == "__main__":
    main()
