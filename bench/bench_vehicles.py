"""Several vehicles and the 3D view's DOP layer against the control loop.

    python bench/bench_vehicles.py [--seconds 15] [--heights 12]
    python bench/bench_vehicles.py --station 8 [--seconds 300] [--clients 100] [--normal-user] [--in-process]

1. Loop timing with one simulated vehicle, then two (each its own 200 Hz loop thread), same run.
2. One vehicle's loop while DOP layers are computed for `--heights` heights: in a thread of the
   server's process (the baseline), then in the worker process the view uses (backend/dop_layer.py).
Prints tick and lateness figures and their ratios; asserts nothing.  The worker's start-up (spawn and
imports) is reported apart from the computation.

--station N (issue 25 item 7): the station as `qball serve --vehicles N` runs it (the loops in the loop process,
backend/loopproc.py; --in-process: in the server's), each vehicle hovering its own mission at its start, with
--clients telemetry WebSocket clients spread over the vehicles (in a process of their own, as browsers), for
--seconds: every vehicle's ticks and deadline misses, and their sum.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def _state(folder: Path, vehicles: int):
    from backend.settings import load_settings
    from backend.state import build_state

    st = build_state(load_settings().model_copy(update={"data_dir": folder, "operator_token": "bench-token"}),
                     vehicles=vehicles)
    st.start()
    for s in st.sessions.values():
        s.running.wait(120)
    return st


def _measure(st, seconds: float, during=None) -> dict:
    for s in st.sessions.values():
        s.timing.clear_window()
    misses0 = {n: s.timing.deadline_misses for n, s in st.sessions.items()}
    ticks0 = {n: s.timing.ticks for n, s in st.sessions.items()}
    worker = threading.Thread(target=during) if during else None
    if worker:
        worker.start()
    time.sleep(seconds)
    if worker:
        worker.join()
    out = {}
    for n, s in st.sessions.items():
        x = s.timing.stats()
        out[n] = {"ticks": x["ticks"] - ticks0[n], "misses": x["deadline_misses"] - misses0[n],
                  "tick_p99_ms": x["tick_p99_ms"], "late_p99_ms": x["lateness_p99_ms"]}
    return out


def _line(label: str, r: dict) -> str:
    return "  ".join(f"{label} {n}: {v['ticks']} ticks, {v['misses']} late, tick p99 {v['tick_p99_ms']:.3f} ms, "
                     f"lateness p99 {v['late_p99_ms']:.2f} ms" for n, v in r.items())


def station_scale(a) -> int:
    """`qball serve --vehicles N` with telemetry clients: every loop's misses (see the module doc)."""
    import json
    import subprocess

    import httpx
    import uvicorn
    import yaml

    sys.path.insert(0, str(ROOT / "tests"))
    sys.path.insert(0, str(ROOT / "bench"))
    from bench_server import free_port
    from backend import deadlines, workers
    from backend.commands.serve import build
    from sim.config import CONFIG_DIR

    tmp = Path(tempfile.mkdtemp(prefix="qball-bench-vehicles-"))
    doc = yaml.safe_load((CONFIG_DIR / "server.yaml").read_text())
    # N vehicles 0.6 m apart on a grid inside the flyable zone (x -1.5..2, y -1.5..1)
    doc["vehicles"] = [{"name": f"qb{k + 1}", "start_position_m": [-1.2 + 0.6 * (k % 4), 0.6 - 0.6 * (k // 4), 0.0]}
                       for k in range(a.station)]
    if a.normal_user:
        doc["loop_realtime_priority"] = None
    (tmp / "server.yaml").write_text(yaml.safe_dump(doc))
    token = "bench-vehicles-token"
    args = argparse.Namespace(settings=tmp / "server.yaml", host=None, port=None, viser_port=None,
                              data_dir=tmp / "data", token=token, config=None, seed=0, speed=1.0, vehicle=None,
                              vehicle_file=None, vehicles=a.station, link=None, link_role=None, link_layout=None,
                              link_peer=None)
    state, app = build(args, loop_process=not a.in_process)
    deadlines.apply_settings(state)
    if state.loop_process is not None:
        print(deadlines.lower_process_priority(state.settings.api_nice, keep=(state.loop_process.supervisor_tid,)))
    workers.start()
    t0 = time.perf_counter()
    state.start()
    for s in state.sessions.values():
        s.running.wait(120)
    print(f"{a.station} vehicles up in {time.perf_counter() - t0:.1f} s "
          f"({'in-process loops' if a.in_process else f'loop process {state.loop_process.pid}'})")
    port = free_port()
    srv = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    threading.Thread(target=srv.run, daemon=True).start()
    while not srv.started:
        time.sleep(0.05)
    c = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30)
    h = {"Authorization": f"Bearer {token}"}
    h["X-Control-Lease"] = c.post("/api/control/acquire", json={"operator": "bench"}, headers=h).json()["lease"]
    try:
        for name, slot in zip(state.sessions, state.settings.vehicles):
            x, y, _ = slot.start_position_m
            m = {"name": f"hover_{name}", "kind": "waypoints", "duration_s": a.seconds + 120, "land_at_end": False,
                 "waypoints": [{"x_m": x, "y_m": y, "height_m": 0.8, "wait_s": 0.0}]}
            r = c.post("/api/missions", json=m, headers=h)
            assert r.status_code == 201, r.text
            r = c.post("/api/vehicle/arm", params={"vehicle": name}, json={"mission": m["name"]}, headers=h)
            assert r.status_code == 200, r.text
            assert c.post("/api/vehicle/takeoff", params={"vehicle": name}, headers=h).status_code == 200
        time.sleep(8.0)                       # every vehicle off the ground
        urls = ",".join(f"ws://127.0.0.1:{port}/ws/telemetry?vehicle={n}" for n in state.sessions)
        ws = subprocess.Popen([sys.executable, str(ROOT / "bench" / "bench_server.py"), "--clients-of", urls,
                               "--clients", str(a.clients), "--stalled", "0", "--seconds", str(a.seconds + 6)],
                              stdout=subprocess.PIPE, text=True)
        time.sleep(3.0)
        before = {n: s.timing.stats() for n, s in state.sessions.items()}
        time.sleep(a.seconds)
        after = {n: s.timing.stats() for n, s in state.sessions.items()}
        out, _ = ws.communicate(timeout=a.seconds + 90)
        counts = json.loads(out.strip().splitlines()[-1])
        flying = {n: (s.snapshot() or {}).get("fsm_state_name") for n, s in state.sessions.items()}
    finally:
        srv.should_exit = True
        state.stop()
        workers.shutdown()
    ticks = misses = 0
    for n in before:
        t = after[n]["ticks"] - before[n]["ticks"] + after[n]["skipped_ticks"] - before[n]["skipped_ticks"]
        m = after[n]["deadline_misses"] - before[n]["deadline_misses"]
        ticks, misses = ticks + t, misses + m
        print(f"  {n}: {t} ticks, {m} missed ({100 * m / max(t, 1):.3f} %), lateness p99 "
              f"{after[n]['lateness_p99_ms']:.2f} ms, tick p99 {after[n]['tick_p99_ms']:.3f} ms, {flying[n]}")
    rates = [k / (a.seconds + 6) for k in counts]
    print(f"{a.station} vehicles, {a.clients} clients, {a.seconds:g} s: {ticks} ticks, {misses} missed "
          f"({100 * misses / max(ticks, 1):.3f} %); priority {next(iter(state.sessions.values())).priority}; "
          f"client frames/s min {min(rates):.1f} median {sorted(rates)[len(rates) // 2]:.1f}")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--heights", type=int, default=12)
    ap.add_argument("--station", type=int, default=None, metavar="N", help="qball serve --vehicles N with clients")
    ap.add_argument("--clients", type=int, default=100, help="telemetry clients (--station)")
    ap.add_argument("--normal-user", action="store_true", help="the loops at normal priority (--station)")
    ap.add_argument("--in-process", action="store_true", help="the loops in the server's process (--station)")
    args = ap.parse_args()
    if args.station:
        return station_scale(args)
    from backend.dop_layer import DopLayers, compute, load_layer_config
    from backend.settings import load_settings

    with tempfile.TemporaryDirectory() as d:
        one = _state(Path(d) / "one", 1)
        r1 = _measure(one, args.seconds)
        print(_line("1 vehicle ", r1))
        # the layer computations against the one-vehicle loop: in-process thread, then the worker process
        v = load_settings().view.lab_bounds_m
        cfg = load_layer_config()
        heights = [0.2 + 0.1 * k for k in range(args.heights)]
        took = {}

        def timed(key, fn):
            def run():
                t0 = time.perf_counter()
                for h in heights:
                    fn(h)
                took[key] = time.perf_counter() - t0
            return run
        r_thread = _measure(one, args.seconds, timed("thread", lambda h: compute(None, (v.x, v.y), h, False, cfg)))
        layers = DopLayers((v.x, v.y), cfg)
        t0 = time.perf_counter()
        layers.get(2.5).result()
        startup = time.perf_counter() - t0
        r_worker = _measure(one, args.seconds, timed("worker", lambda h: layers.get(h).result()))
        layers.close()
        one.stop()
        print(_line("layers in a thread ", r_thread))
        print(_line("layers in the worker", r_worker))
        print(f"{args.heights} layers: {took['thread']:.2f} s in a thread, {took['worker']:.2f} s in the worker; "
              f"the worker's start-up (spawn, imports, first layer) apart: {startup:.2f} s")
        base, th, wk = r1["qb1"]["late_p99_ms"], r_thread["qb1"]["late_p99_ms"], r_worker["qb1"]["late_p99_ms"]
        print(f"lateness p99 ratio against no layers: thread {th / max(base, 1e-9):.2f}, worker {wk / max(base, 1e-9):.2f}")
        two = _state(Path(d) / "two", 2)
        r2 = _measure(two, args.seconds)
        two.stop()
        print(_line("2 vehicles", r2))
        print(f"lateness p99 ratio, two vehicles against one: "
              f"{max(x['late_p99_ms'] for x in r2.values()) / max(base, 1e-9):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
