"""Closed-loop lockstep throughput: vehicle-steps per second at N = 1, 10, 100, 1000 against one Flight.

    NUMBA_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python bench/bench_lockstep.py [--seconds 10] [--sizes 1,10,100,1000]
        [--processes 5]

Every vehicle flies the hover mission's take-off and hover with sensors, noise and the full flight software
(`sim/lockstep.py` `Lockstep`: exactly `sim.flight.tick` per vehicle, in one compiled call); each vehicle has its
own seed, and every fourth a weak rotor and wind, so the lockstep batch is not N copies of one flight.  The baseline
is the single-vehicle compiled loop (`Flight.run`, one log row per tick) in the same run; for scale, also
flights flown one at a time as `qball sim` flies them (`fly_mission`: take-off included, recording and
`mission_metrics`), what a campaign would do without the lockstep batch, and both loops again in a child process
with numba's atomic reference counts (what sim/__init__.py turns off).  Compile time is
measured apart (a fresh process with an empty numba cache).  Rates are best of --repeats; both wall clock
and this thread's CPU time are printed (the machine is shared: CPU time is what the code costs, wall clock
what a user waits), with the load average.  Then every rate again in --processes fresh processes, one after
the other, as min / median / max (the same compiled loop has run at 2x different speeds from one process to
the next), with the fleet target judged on the slowest.  Nothing here is asserted.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from sim.flightspec import FlightSpec, resolve  # noqa: E402
from sim.mission import FLY_THROTTLE  # noqa: E402
from sim.scenario import mission_flight  # noqa: E402

MISSION = "hover"
TAKEOFF_S = 7.0          # throttle up at 0, airborne and hovering by then: the timed part is steady flight
FLEET_TARGET_STEPS_S = 1e6   # issue 25 item 6: vehicle-steps/s at N = 1000, on the slowest of the fresh processes


def _configs(n: int):
    """n (mission, sim, gains, seed): every fourth vehicle with a 5 % weak rotor 3 and a 0.1 N wind."""
    odd = resolve(FlightSpec(mission=MISSION, effects={"motor_gain_mismatch": {"d3": -0.05}}, wind={"fx_n": 0.1}))
    plain = resolve(FlightSpec(mission=MISSION))
    return [(*(odd if i % 4 == 3 else plain), i) for i in range(n)]


def _timed(fn) -> tuple[float, float]:
    w0, c0 = time.perf_counter(), time.thread_time()
    fn()
    return time.perf_counter() - w0, time.thread_time() - c0


def lockstep_rate(n: int, seconds: float, repeats: int) -> tuple[float, float]:
    """Best (wall, cpu) vehicle-steps/s of a lockstep batch of n flying `seconds` after take-off."""
    from sim.lockstep import Lockstep
    configs = _configs(n)
    best_w = best_c = 0.0
    for _ in range(repeats):
        flights = [mission_flight(m, s, g, seed) for m, s, g, seed in configs]
        dt = flights[0].dt
        ticks = int(round((TAKEOFF_S + seconds) / dt))
        batch = Lockstep(flights, [ticks] * n, [[(0, "throttle", FLY_THROTTLE)]] * n)
        batch.run(int(round(TAKEOFF_S / dt)))     # take off and settle: not timed
        before = batch.steps
        wall, cpu = _timed(batch.run)
        steps = batch.steps - before
        best_w, best_c = max(best_w, steps / wall), max(best_c, steps / cpu)
    return best_w, best_c


def single_rate(seconds: float, repeats: int) -> tuple[float, float]:
    """Best (wall, cpu) steps/s of one Flight's compiled run() (log row per tick), after take-off."""
    f = mission_flight(*_configs(1)[0])
    f.set_input("throttle", FLY_THROTTLE)
    f.run(TAKEOFF_S)
    n = int(round(seconds / f.dt))
    best_w = best_c = 0.0
    for _ in range(repeats):
        wall, cpu = _timed(lambda: f.run(seconds))
        best_w, best_c = max(best_w, n / wall), max(best_c, n / cpu)
    return best_w, best_c


def per_flight_rate(n: int, seconds: float) -> tuple[float, float]:
    """(wall, cpu) vehicle-steps/s of n flights flown one after the other the way `qball sim` does
    (sim/scenario.py fly_mission: recording kept, then mission_metrics): a campaign's loop without the lockstep batch."""
    from sim.scenario import fly_mission
    configs = _configs(n)
    dt = configs[0][1].settings.dt_s
    duration = TAKEOFF_S + seconds
    wall, cpu = _timed(lambda: [fly_mission(m, s, g, seed, duration) for m, s, g, seed in configs])
    steps = n * int(round(duration / dt))
    return steps / wall, steps / cpu


# A fresh process with an empty numba cache: import, build one vehicle, first call of each loop.
_COLD_WORKER = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
from sim.lockstep import Lockstep
from sim.flightspec import FlightSpec, resolve
from sim.scenario import mission_flight
config = resolve(FlightSpec(mission="hover"))
t0 = time.perf_counter()
mission_flight(*config).run(0.005)
t1 = time.perf_counter()
Lockstep([mission_flight(*config)], [1]).run(1)
t2 = time.perf_counter()
print(json.dumps({"single": t1 - t0, "lockstep": t2 - t1}))
"""


def compile_times() -> dict:
    """Cold compile seconds of Flight.run (tick and its callees) and then of Lockstep.run (on top), in a fresh
    process with an empty numba cache."""
    import json
    import subprocess
    import tempfile
    with tempfile.TemporaryDirectory() as cache:
        out = subprocess.run([sys.executable, "-c", _COLD_WORKER, str(ROOT)], capture_output=True, text=True,
                             check=True, env={**os.environ, "NUMBA_CACHE_DIR": cache})
    return json.loads(out.stdout.strip().splitlines()[-1])


def child_rates(seconds: float, repeats: int, sizes: list[int], atomic: bool = False) -> dict:
    """Single and lockstep batch cpu rates ({"single": r, "lockstep": {n: r}}) in a fresh child process (warm
    numba cache); atomic: with numba's atomic reference counts (what sim/__init__.py turns off)."""
    import json
    import subprocess
    env = {**os.environ, **({"QBALL_NUMBA_ATOMIC_REFCOUNTS": "1"} if atomic else {})}
    out = subprocess.run([sys.executable, __file__, "--rates-only", "--seconds", str(seconds), "--repeats",
                          str(repeats), "--sizes", ",".join(map(str, sizes))], capture_output=True, text=True,
                         check=True, env=env)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    return {"single": r["single"], "lockstep": {int(k): v for k, v in r["lockstep"].items()}}


def spread(values: list[float]) -> str:
    """min / median / max of a row's figures over fresh processes."""
    import statistics
    return f"{min(values):12.0f} {statistics.median(values):12.0f} {max(values):12.0f}"


def processes_table(k: int, seconds: float, repeats: int, sizes: list[int], target: float) -> None:
    """Every rate in k fresh processes, one after the other: min / median / max per row (issue 25 item 6:
    the same compiled loop had run at 2x different speeds in two processes)."""
    runs = [child_rates(seconds, repeats, sizes) for _ in range(k)]
    print(f"\n{k} fresh processes, cpu steps/s (load average {os.getloadavg()[0]:.1f}):")
    print(f"{'case':40s} {'min':>12s} {'median':>12s} {'max':>12s}")
    print(f"{'single Flight.run':40s} {spread([r['single'] for r in runs])}")
    for n in sizes:
        print(f"{f'Lockstep, N = {n}':40s} {spread([r['lockstep'][n] for r in runs])}")
    if 1000 in sizes:
        low = min(r["lockstep"][1000] for r in runs)
        print(f"fleet target >= {target:.0e} vehicle-steps/s at N = 1000 on the slowest process: "
              f"{low:.3g} ({'met' if low >= target else 'not met'})")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated seconds timed per vehicle")
    ap.add_argument("--sizes", default="1,10,100,1000")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-compile", action="store_true", help="skip the cold-compile measurement")
    ap.add_argument("--processes", type=int, default=5, help="fresh processes for the spread table (0: none)")
    ap.add_argument("--rates-only", action="store_true", help=argparse.SUPPRESS)   # a child: rates as JSON
    a = ap.parse_args()
    sizes = [int(s) for s in a.sizes.split(",")]
    if a.rates_only:
        import json
        print(json.dumps({"single": single_rate(a.seconds, a.repeats)[1],
                          "lockstep": {n: lockstep_rate(n, a.seconds, a.repeats if n < 1000 else max(1, a.repeats - 1))[1]
                                       for n in sizes}}))
        return
    print(f"NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', '(unset: all cores)')}  "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', '(unset)')}  "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    if not a.no_compile:
        c = compile_times()
        print(f"cold compile (fresh process, empty numba cache): Flight.run {c['single']:.1f} s, "
              f"then Lockstep.run {c['lockstep']:.1f} s more")
    base_w, base_c = single_rate(a.seconds, a.repeats)
    print(f"{'case':40s} {'wall steps/s':>14s} {'cpu steps/s':>14s} {'x single (cpu)':>15s}")
    print(f"{'single Flight.run (baseline)':40s} {base_w:14.0f} {base_c:14.0f} {1.0:15.2f}")
    w, c = per_flight_rate(10, a.seconds)
    print(f"{'10 x fly_mission (recording + metrics)':40s} {w:14.0f} {c:14.0f} {c / base_c:15.2f}")
    for n in sizes:
        w, c = lockstep_rate(n, a.seconds, a.repeats if n < 1000 else max(1, a.repeats - 1))
        print(f"{f'Lockstep, N = {n}':40s} {w:14.0f} {c:14.0f} {c / base_c:15.2f}")
    atomic = child_rates(a.seconds, a.repeats, sizes[-1:], atomic=True)
    print(f"with numba's atomic reference counts (QBALL_NUMBA_ATOMIC_REFCOUNTS=1, sim/__init__.py), cpu steps/s: "
          f"single {atomic['single']:.0f}, Lockstep N = {sizes[-1]} {atomic['lockstep'][sizes[-1]]:.0f}; plain "
          f"counts are x{base_c / atomic['single']:.2f} and x{c / atomic['lockstep'][sizes[-1]]:.2f}")
    if a.processes:
        processes_table(a.processes, a.seconds, a.repeats, sizes, FLEET_TARGET_STEPS_S)
    print(f"load average at the end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
