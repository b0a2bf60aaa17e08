"""Two vehicles and the 3D view's DOP layer against the control loop.

    python bench/bench_vehicles.py [--seconds 15] [--heights 12]

1. Loop timing with one simulated vehicle, then two (each its own 200 Hz loop thread), same run.
2. One vehicle's loop while DOP layers are computed for `--heights` heights: in a thread of the
   server's process (the baseline), then in the worker process the view uses (backend/dop_layer.py).
Prints tick and lateness figures and their ratios; asserts nothing.  The worker's start-up (spawn and
imports) is reported apart from the computation.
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
        s.timing.compute.clear(), s.timing.late.clear()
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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--heights", type=int, default=12)
    args = ap.parse_args()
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
