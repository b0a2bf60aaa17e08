"""Simulator speed: simulated seconds per wall second, and vehicle-steps per second.

    python bench/bench_sim.py [--seconds 60] [--no-rotorpy] [--baseline REV] [--c-steps N] [--c-only] [--cold]

Measures, in one run: the open-loop 6DOF (RK4 and Euler), the closed loop with
sensors and the full flight software (compiled loop, and the per-tick path the
server uses), the batched stepper at N = 1, 100, 10 000, and RotorPy's
closed-loop hover (installed on first use into bench/.venv-rotorpy, its own
environment, never a project dependency).  Prints ratios against RotorPy and
against real time.  With --baseline REV (a git revision, e.g. HEAD~1) the
closed loop of that revision's source (exported with `git archive`) and of this
tree are measured alike, each in a fresh process with an empty numba cache:
the cold-start compile time, the steps/s and the per-tick Flight.tick() time,
side by side, with their ratio.
First of all, one RK4 plant step against a C reference of the same maths
(bench/rk4_ref.c, built with the system compiler at -O3 and called through
ctypes; skipped with a message where no compiler exists): the two are checked
to agree on hover, tilted, spinning and all-aero states, then N steps are timed
in a loop inside each language, best of 5, and the ratio numba / C printed
(--c-only: that and nothing else).
--cold: only a first run's compile, in a fresh process with an empty numba cache (QBALL_NUMBA_CACHE), per
group in the order a user meets them: the flight loop (what `qball serve` and `qball sim` compile first),
the IDVD planner, DOP, diagnosis (each on its first use); wall and CPU seconds and the compiled functions,
with the load average (a loaded machine inflates wall time far more than CPU time).
The per-tick row is printed in us against its target (issue 25 item 4, <= 3 us), with the same ticks through
the path before (numba's dispatcher on fresh argument tuples) interleaved in this process, as a ratio.
Timings are wall clock: nothing here is asserted.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from sim import layout as L  # noqa: E402
from sim.config import load_sim_config  # noqa: E402
from sim.dynamics import simulate, step_batch, step_ws  # noqa: E402
from sim.flight import Flight  # noqa: E402
from sim.guidance.waypoints import Waypoint  # noqa: E402
from sim.vehicle import initial_state, vehicle_params  # noqa: E402

DT = 0.005


def best_of(fn, repeats=3):
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def open_loop(seconds, method):
    cfg = load_sim_config()
    p = vehicle_params(cfg)
    x = initial_state(p, position=(0, 0, 1000.0), motors=0.0286)
    n = int(seconds / DT)
    U = np.tile([0.0787, 0.0785, 0.0786, 0.0786], (n, 1))
    simulate(x.copy(), U[:10], np.zeros(3), p, DT, method)     # compile
    return n / best_of(lambda: simulate(x.copy(), U, np.zeros(3), p, DT, method))


@njit(cache=False, error_model="numpy")
def _numba_run(x, u, f_ext, p, dt, n_steps, ws):
    """n_steps RK4 steps with the inputs held: the timing loop, inside numba (the C side: rk4_run)."""
    for _ in range(n_steps):
        step_ws(x, u, f_ext, p, dt, L.RK4, ws)


def rk4_against_c(n_steps: int, repeats: int = 5) -> None:
    """One RK4 plant step, numba against the C reference, on the same arrays, side by side in this process."""
    import rk4_ref
    ref = rk4_ref.build()
    if ref is None:
        print(f"RK4 step against C: skipped ({rk4_ref.build.reason})")
        print()
        return
    p = vehicle_params(load_sim_config())
    worst = max(rk4_ref.max_relative_difference(ref, x, u, f, pp, DT, 200) for _, x, u, f, pp in rk4_ref.cases(p))
    print(f"RK4 step against C (bench/rk4_ref.c, {' '.join(rk4_ref.CFLAGS)}): "
          f"{len(rk4_ref.cases(p))} cases x 200 steps agree to {worst:.1e} relative")
    if not worst <= 1e-12:
        print("  the C reference is not the same maths as sim/dynamics.py: no timing")
        print()
        return
    _, xa, ua, fa, pa = rk4_ref.cases(p)[3]                              # every aero term on, with wind
    xa = xa.copy()
    xa[L.Z] = 1000.0                                                    # far above the floor
    runs = [("this vehicle, hover", initial_state(p, position=(0, 0, 1000.0), motors=0.0286),
             np.array([0.0787, 0.0785, 0.0786, 0.0786, 0, 0, 0, 0]), np.zeros(3), p),
            ("every aero term and battery sag on, wind", xa, ua, fa, pa)]
    ws = np.empty((5, L.NX))
    _numba_run(runs[0][1].copy(), runs[0][2], runs[0][3], p, DT, 10, ws)   # compile
    print(f"  {n_steps} steps in a loop in each language, best of {repeats}")
    print(f"  {'state':42s} {'numba ns/step':>14s} {'C ns/step':>10s} {'numba / C':>10s}  final states")
    for name, x0, u, f, pp in runs:
        xn, xc = x0.copy(), x0.copy()
        t_n = best_of(lambda: _numba_run(xn, u, f, pp, DT, n_steps, ws), repeats)
        t_c = best_of(lambda: ref.run(xc, u, f, pp, DT, n_steps), repeats)
        same = "bit-identical" if np.array_equal(xn, xc) else f"differ by {np.max(np.abs(xn - xc)):.1e}"
        print(f"  {name:42s} {t_n / n_steps * 1e9:14.1f} {t_c / n_steps * 1e9:10.1f} {t_n / t_c:10.2f}  {same}")
    print("  (target: numba / C <= 2)")
    print()


def closed_loop(seconds):
    f = Flight(waypoints=[Waypoint(0.0, 0.0, 0.5)], seed=0)
    f.set_input("throttle", 0.6)
    f.run(5.0)                                                # compile + take off
    n = int(seconds / DT)
    return n / best_of(lambda: f.run(seconds))


PER_TICK_TARGET_US = 3.0   # issue 25 item 4: one Flight.tick() on the server's path


def per_tick(n_ticks=1000, repeats=20):
    """Ticks/s of one Flight.tick() at a time (the server's path), best of `repeats` runs of n_ticks; the rows
    are dropped as they come (a list of 20 000 kept rows measured the allocator's page faults as well)."""
    f = Flight(waypoints=[Waypoint(0.0, 0.0, 0.5)], seed=0)
    f.set_input("throttle", 0.6)
    f.run(5.0)
    for _ in range(100):
        f.tick()

    def ticks():
        for _ in range(n_ticks):
            f.tick()
    return n_ticks / best_of(ticks, repeats)


class _SlicedNoise:
    """sim.sensors.NoiseSource as it was before issue 25 item 4 (a Python int cursor, rows sliced in Python): the
    same stream of rows, for the path before."""

    def __init__(self, seed, block=4096):
        from sim.sensors import NNOISE, noise_generator
        self.gen, self.block, self.rows, self.i = noise_generator(seed), block, np.empty((0, NNOISE)), 0

    def take(self, n):
        from sim.sensors import NNOISE, draw_noise
        if self.i + n > len(self.rows):
            left = len(self.rows) - self.i
            rows = np.empty((max(self.block, n), NNOISE))
            rows[:left] = self.rows[self.i:]
            draw_noise(self.gen, rows[left:])
            self.rows, self.i = rows, 0
        out = self.rows[self.i:self.i + n]
        self.i += n
        return out


def per_tick_side_by_side(n_ticks=1000, repeats=30):
    """One Flight.tick() (the bound entry point) against the same tick through numba's dispatcher on fresh
    argument tuples and a Python noise slice (the path before issue 25 item 4), two flights alike, their runs
    of n_ticks interleaved in this process so a load change hits both: (us bound, us dispatcher)."""
    from sim.flight import tick

    def flight(noise=None):
        f = Flight(waypoints=[Waypoint(0.0, 0.0, 0.5)], seed=0)
        if noise is not None:
            f.noise = noise
        f.set_input("throttle", 0.6)
        f.run(5.0)
        return f
    a, b = flight(), flight(_SlicedNoise(0))

    def bound():
        for _ in range(n_ticks):
            a.tick()

    def dispatched():
        for _ in range(n_ticks):
            row = np.empty(b.nlog)
            tick(*b.groups(), b.noise.take(1)[0], row, b.dt, b.method)
    bound()
    dispatched()
    best = [float("inf"), float("inf")]
    for _ in range(repeats):
        for j, fn in enumerate((bound, dispatched)):
            t0 = time.perf_counter()
            fn()
            best[j] = min(best[j], time.perf_counter() - t0)
    assert np.array_equal(a.x, b.x)      # the two paths flew the same flight
    return best[0] / n_ticks * 1e6, best[1] / n_ticks * 1e6


def batched(n_vehicles, n_steps):
    cfg = load_sim_config()
    p = vehicle_params(cfg)
    X = np.tile(initial_state(p, position=(0, 0, 1000.0), motors=0.0286), (n_vehicles, 1))
    rng = np.random.default_rng(0)
    U = 0.0786 + 0.0005 * rng.standard_normal((n_vehicles, 4))
    F = np.zeros((n_vehicles, 3))
    P = np.tile(p, (n_vehicles, 1))
    step_batch(X, U, F, P, DT, L.RK4, 1)
    return n_vehicles * n_steps / best_of(lambda: step_batch(X, U, F, P, DT, L.RK4, n_steps))


# A fresh process per tree: imports `sim` from ROOT, compiles into an empty cache, then times the closed loop.
_TREE_WORKER = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
t0 = time.perf_counter()
from sim.flight import Flight
try:
    from sim.guidance.waypoints import Waypoint
except ImportError:
    from sim.flight import Waypoint
f = Flight(waypoints=[Waypoint(0.0, 0.0, 0.5)], seed=0)
f.set_input("throttle", 0.6)
f.run(0.005)
compile_s = time.perf_counter() - t0
f.run(5.0)
seconds = float(sys.argv[2])
best = float("inf")
for _ in range(3):
    t0 = time.perf_counter()
    f.run(seconds)
    best = min(best, time.perf_counter() - t0)
# the server's path: one Flight.tick() at a time (Python around the compiled tick), best of many short runs
for _ in range(100):
    f.tick()
tick_best = float("inf")
for _ in range(20):
    t0 = time.perf_counter()
    for _ in range(1000):
        f.tick()
    tick_best = min(tick_best, time.perf_counter() - t0)
print(json.dumps({"compile_s": compile_s, "steps_per_s": seconds / 0.005 / best, "tick_us": tick_best / 1000 * 1e6}))
"""


def closed_loop_of_tree(root: Path, seconds: float) -> dict:
    import tempfile
    with tempfile.TemporaryDirectory() as cache:
        out = subprocess.run([sys.executable, "-c", _TREE_WORKER, str(root), str(seconds)], capture_output=True,
                             text=True, check=True, env={**os.environ, "NUMBA_CACHE_DIR": cache})
    return json.loads(out.stdout.strip().splitlines()[-1])


def against_baseline(rev: str, seconds: float) -> None:
    import tarfile
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "sim", "configs"], capture_output=True,
                                 check=True).stdout
        with tarfile.open(fileobj=__import__("io").BytesIO(archive)) as tf:
            tf.extractall(tmp, filter="data")
        runs = {"baseline": [], "this tree": []}
        for _ in range(2):   # alternated, so a load change on the machine hits both alike
            runs["baseline"].append(closed_loop_of_tree(Path(tmp), seconds))
            runs["this tree"].append(closed_loop_of_tree(ROOT, seconds))
    best = {k: max(r["steps_per_s"] for r in v) for k, v in runs.items()}
    comp = {k: min(r["compile_s"] for r in v) for k, v in runs.items()}
    tick = {k: min(r.get("tick_us", float("nan")) for r in v) for k, v in runs.items()}
    print(f"closed loop + sensors + flight software, against {rev} (fresh process, empty numba cache)")
    print(f"{'':24s} {'steps/s':>12s} {'cold compile s':>15s} {'per-tick us':>12s}")
    for k in runs:
        print(f"{k:24s} {best[k]:12.0f} {comp[k]:15.1f} {tick[k]:12.1f}")
    print(f"{'ratio this / baseline':24s} {best['this tree'] / best['baseline']:12.2f} "
          f"{comp['this tree'] / comp['baseline']:15.2f} {tick['this tree'] / tick['baseline']:12.2f}")
    print()


# A fresh process: an empty numba cache, then each group's first use, timed (wall and CPU) and counted.
_COLD_WORKER = r"""
import json, sys, time
t00, c00 = time.perf_counter(), time.process_time()
import numpy as np
from numba.core import event
compiled = [0]
class Count(event.Listener):
    def on_start(self, e): pass
    def on_end(self, e): compiled[0] += 1
event.register("numba:compile", Count())
rows = []
def group(name, fn):
    n0, t0, c0 = compiled[0], time.perf_counter(), time.process_time()
    fn()
    rows.append({"group": name, "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
                 "functions": compiled[0] - n0})
def imports():
    import sim, sim.flight  # noqa: F401
def flight():
    from backend.firstrun import compile_flight
    compile_flight()
def planner():
    from sim.planning import kernel
    kernel.warm_up()
def dop():
    from sim.dop.cameras import CameraArray
    from sim.dop.config import load_camera_file
    from sim.dop.dop import pseudorange_dop
    from sim.dop.maps import grid_points
    cfg = load_camera_file()
    pseudorange_dop(grid_points(np.linspace(*cfg.room.x_m, 20), np.linspace(*cfg.room.y_m, 20), 1.0),
                    CameraArray.from_config(cfg))
def diagnosis():
    import sim.diagnosis.pipeline  # noqa: F401
group("imports (numpy, numba, sim)", imports)
group("flight loop", flight)
group("IDVD planner", planner)
group("DOP", dop)
group("diagnosis", diagnosis)
print(json.dumps({"rows": rows, "total_wall_s": time.perf_counter() - t00, "total_cpu_s": time.process_time() - c00}))
"""


def cold(runs: int = 1) -> None:
    """A first run's compile per group, in fresh processes with empty caches (the best of `runs`)."""
    import tempfile
    load0 = os.getloadavg()
    results = []
    for _ in range(runs):
        with tempfile.TemporaryDirectory() as cache:
            out = subprocess.run([sys.executable, "-c", _COLD_WORKER], capture_output=True, text=True, check=True,
                                 cwd=ROOT, env={**os.environ, "QBALL_NUMBA_CACHE": cache,
                                                "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])})
        results.append(json.loads(out.stdout.strip().splitlines()[-1]))
    load1 = os.getloadavg()
    best = min(results, key=lambda r: r["total_cpu_s"])
    print(f"first-run compile, fresh process, empty numba cache ({os.cpu_count()} cores, load average "
          f"{load0[0]:.1f} before, {load1[0]:.1f} after; best of {runs} by CPU time)")
    print(f"{'group':32s} {'wall s':>8s} {'CPU s':>8s} {'functions':>10s}")
    for r in best["rows"]:
        print(f"{r['group']:32s} {r['wall_s']:8.1f} {r['cpu_s']:8.1f} {r['functions']:10d}")
    print(f"{'whole process':32s} {best['total_wall_s']:8.1f} {best['total_cpu_s']:8.1f}")


def rotorpy(steps):
    env = ROOT / "bench" / ".venv-rotorpy"
    py = env / "bin" / "python"
    if not py.exists():
        print("installing RotorPy into bench/.venv-rotorpy (first run only) ...", file=sys.stderr)
        subprocess.run([sys.executable, "-m", "venv", str(env)], check=True)
        subprocess.run([str(py), "-m", "pip", "install", "-q", "rotorpy"], check=True)
    out = subprocess.run([str(py), str(ROOT / "bench" / "rotorpy_worker.py"), str(steps)],
                         capture_output=True, text=True, check=True, env={**os.environ, "MPLBACKEND": "Agg"})
    return json.loads(out.stdout.strip().splitlines()[-1])["steps_per_s"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per single-vehicle case")
    ap.add_argument("--no-rotorpy", action="store_true")
    ap.add_argument("--baseline", default=None, metavar="REV",
                    help="also time the closed loop of this git revision (e.g. HEAD~1) against this tree")
    ap.add_argument("--c-steps", type=int, default=1_000_000, help="RK4 steps per timing of numba against C")
    ap.add_argument("--c-only", action="store_true", help="only the RK4 step against the C reference")
    ap.add_argument("--cold", action="store_true",
                    help="only a first run's compile per group (fresh process, empty numba cache)")
    ap.add_argument("--cold-runs", type=int, default=1, help="fresh processes for --cold (the best is printed)")
    a = ap.parse_args()
    if a.cold:
        cold(a.cold_runs)
        return
    rk4_against_c(a.c_steps)
    if a.c_only:
        return
    if a.baseline:
        against_baseline(a.baseline, a.seconds)
    rt = 1.0 / DT   # steps per second of real time
    rows = []
    base = None
    if not a.no_rotorpy:
        base = rotorpy(2000)
        rows.append(("RotorPy closed-loop hover (SE3 control), baseline", base))
    rows.append(("open loop 6DOF, RK4", open_loop(a.seconds, L.RK4)))
    rows.append(("open loop 6DOF, Euler", open_loop(a.seconds, L.EULER)))
    rows.append(("closed loop + sensors + flight software, compiled run()", closed_loop(a.seconds)))
    tick_rate = per_tick()
    rows.append(("closed loop + sensors, per-tick Flight.tick() (server path)", tick_rate))
    print(f"{'case':64s} {'steps/s':>12s} {'x real time':>12s} {'x RotorPy':>10s}")
    for name, sps in rows:
        ratio = f"{sps / base:10.0f}" if base else f"{'-':>10s}"
        print(f"{name:64s} {sps:12.0f} {sps / rt:12.0f} {ratio}")
    print(f"per-tick Flight.tick(): {1e6 / tick_rate:.2f} us, best of 20 x 1000 ticks "
          f"(target: <= {PER_TICK_TARGET_US:g} us; against a revision, side by side: --baseline REV)")
    us_bound, us_disp = per_tick_side_by_side()
    print(f"  side by side in this process, best of 30 x 1000 interleaved: bound entry point {us_bound:.2f} us, "
          f"numba's dispatcher on fresh tuples (the path before) {us_disp:.2f} us, ratio {us_bound / us_disp:.2f}")
    print()
    print(f"{'batched RK4 stepper, N vehicles':64s} {'veh-steps/s':>12s}")
    for n, steps in ((1, 20000), (100, 400), (10000, 10)):
        print(f"{'  N = ' + str(n):64s} {batched(n, steps):12.0f}")


if __name__ == "__main__":
    main()
