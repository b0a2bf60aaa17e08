"""Diagnosis and calibration on the real Crazyflie flights: whole-process wall clock, as a user runs them.

    python bench/bench_real.py [--data ../shared/data/real] [--repeat 2]

Times `qball diagnose` on every NanoBench flight and on the CrazyPAD flights with their unit's good
flights as --baseline, and `qball calibrate` on five NanoBench flights, each as its own process (start-up,
imports, reading the file and the numba cache included).  The first call of the run is reported apart: it
may compile (an empty numba cache).  The baseline, in the same run, is `qball --help` (the process start
and imports every command pays).  Targets (issue 12): 30 s per diagnosed flight, 60 s for a five-flight
calibration; nothing here is asserted.
"""
from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
QBALL = [sys.executable, "-m", "backend.cli"]
VEHICLE = ROOT / "configs" / "vehicle" / "crazyflie21.yaml"
TARGET_DIAGNOSE_S, TARGET_CALIBRATE_S = 30.0, 60.0


CPU: list[float] = []     # CPU seconds (user + system) of the last call: on a loaded machine wall time lies


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def wall(args: list[str]) -> float:
    c0, t0 = _children_cpu(), time.perf_counter()
    r = subprocess.run(QBALL + args, cwd=ROOT, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    CPU[:] = [_children_cpu() - c0]
    if r.returncode != 0:
        raise SystemExit(f"qball {' '.join(args)} failed ({r.returncode}): {r.stderr.strip().splitlines()[-1:]}")
    return dt


def best(args: list[str], repeat: int) -> float:
    """Best wall time of `repeat` runs; CPU holds that run's CPU seconds."""
    runs = []
    for _ in range(repeat):
        runs.append((wall(args), CPU[0]))
    t, CPU[:] = min(runs)[0], [min(runs)[1]]
    return t


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "real")
    ap.add_argument("--repeat", type=int, default=2, help="runs per case; the best is reported")
    a = ap.parse_args(argv)
    nb, cp = a.data / "nanobench", a.data / "crazypad"
    if not nb.is_dir():
        raise SystemExit(f"no real flights at {a.data} (--data)")
    print(f"cores {os.cpu_count()}, OMP/OPENBLAS threads as the CLI sets them (1)")
    tmp = Path(tempfile.mkdtemp(prefix="bench_real_"))
    flights = sorted(nb.glob("*.csv.gz"))
    cold = wall(["diagnose", str(flights[0]), "--vehicle", str(VEHICLE), "--json", str(tmp / "cold.json"), "--quiet"])
    base = best(["--help"], a.repeat)
    print(f"first diagnosis of the run (may compile): {cold:.2f} s;  baseline `qball --help`: {base:.2f} s\n")
    print(f"{'qball diagnose (whole process)':52s} {'wall s':>7s} {'cpu s':>6s} {'x baseline':>10s} {'of target':>9s}")
    worst = 0.0
    for f in flights:
        t = best(["diagnose", str(f), "--vehicle", str(VEHICLE), "--json", str(tmp / "d.json"), "--quiet"], a.repeat)
        worst = max(worst, t)
        print(f"  NanoBench {f.name:40s} {t:7.2f} {CPU[0]:6.2f} {t / base:10.1f} {t / TARGET_DIAGNOSE_S:9.0%}")
    for unit, folder, cls in (("E8", "motor_data", "add_weight_W1_near_M3_M4"),
                              ("E8", "controller_data", "cut_propeller_M3_2mm"),
                              ("E9", "controller_data", "cut_propeller_M3_2mm")):
        good = sorted((cp / folder / "normal_flight").glob(f"{unit}_log*"))
        f = sorted((cp / folder / cls).glob(f"{unit}_log*"))[0]
        t = best(["diagnose", str(f), "--vehicle", str(VEHICLE), "--baseline", *map(str, good),
                  "--json", str(tmp / "t.json"), "--quiet"], a.repeat)
        worst = max(worst, t)
        label = f"CrazyPAD {folder.split('_')[0]}/{cls[:12]}/{f.name} +{len(good)} good"
        print(f"  {label:50s} {t:7.2f} {CPU[0]:6.2f} {t / base:10.1f} {t / TARGET_DIAGNOSE_S:9.0%}")
    five = flights[:5]
    t = best(["calibrate", *map(str, five), "--vehicle", str(VEHICLE), "--out", str(tmp / "cal.yaml"), "--quiet"],
             a.repeat)
    print(f"\n{'qball calibrate, 5 flights (each left out once)':52s} {t:7.2f} {CPU[0]:6.2f} {t / base:10.1f} "
          f"{t / TARGET_CALIBRATE_S:9.0%}")
    print(f"\nworst diagnosis {worst:.2f} s (target {TARGET_DIAGNOSE_S:g} s); calibration {t:.2f} s "
          f"(target {TARGET_CALIBRATE_S:g} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
