"""Diagnosis and calibration on the real Crazyflie flights: whole-process wall clock, as a user runs them.

    python bench/bench_real.py [--data ../shared/data/real] [--repeat 2] [--jobs N] [--root CHECKOUT]

Times `qball diagnose` on every NanoBench flight, on the CrazyPAD flights with their unit's good
flights as --baseline and on a 120 s simulated Qball-X4 flight, and `qball calibrate` on five NanoBench flights, each as its own process (start-up,
imports, reading the file and the numba cache included).  The first call of the run is reported apart: it
may compile (an empty numba cache).  The baseline, in the same run, is `qball --help` (the process start
and imports every command pays).  Targets (issue 25 item 3): 5 s per diagnosed flight, 12 s for a five-flight
calibration; nothing here is asserted.

CPU seconds are the whole process tree's (the command, its fit pool's forkserver and workers,
sim/diagnosis/parallel.py): /proc is read every POLL_S while the command runs, so a worker's time counts
although the command never waits for it.  On a loaded machine wall time lies; compare CPU, or ratios
measured in one run.  --jobs N is passed to the commands (default: theirs, one process per core); --root
times another checkout with this script (a before/after in one session: `git worktree add` or `git archive`
the old commit and pass its folder).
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
TARGET_DIAGNOSE_S, TARGET_CALIBRATE_S = 5.0, 12.0
POLL_S = 0.05             # the process tree's CPU is read this often
TICK_S = 1.0 / os.sysconf("SC_CLK_TCK")

CPU: list[float] = []     # CPU seconds (user + system) of the last call's process tree
EXTRA: list[str] = []     # options for diagnose and calibrate (--jobs N)


def _proc_table() -> dict[int, tuple[int, float]]:
    """pid -> (parent pid, own CPU seconds) of every process."""
    out = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        rest = stat[stat.rindex(")") + 2:].split()
        out[int(d)] = (int(rest[1]), (int(rest[11]) + int(rest[12])) * TICK_S)
    return out


def _poll_tree(root: int, seen: dict[int, float]) -> None:
    table = _proc_table()
    tree, grew = {root}, True
    while grew:
        grew = False
        for pid, (ppid, _) in table.items():
            if ppid in tree and pid not in tree:
                tree.add(pid)
                grew = True
    for pid in tree:
        if pid in table:
            seen[pid] = max(seen.get(pid, 0.0), table[pid][1])


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def wall(args: list[str]) -> float:
    c0, t0 = _children_cpu(), time.perf_counter()
    with tempfile.TemporaryFile("w+") as err:
        p = subprocess.Popen(QBALL + args, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=err, text=True)
        seen: dict[int, float] = {}
        while p.poll() is None:
            _poll_tree(p.pid, seen)
            time.sleep(POLL_S)
        dt = time.perf_counter() - t0
        # the command's own CPU is exact from its rusage once it ended (with whatever it reaped); the rest as
        # last read
        seen[p.pid] = max(seen.get(p.pid, 0.0), _children_cpu() - c0)
        CPU[:] = [sum(seen.values())]
        if p.returncode != 0:
            err.seek(0)
            raise SystemExit(f"qball {' '.join(args)} failed ({p.returncode}): {err.read().strip().splitlines()[-1:]}")
    return dt




def best(args: list[str], repeat: int) -> float:
    """Best wall time of `repeat` runs; CPU holds that run's CPU seconds."""
    runs = []
    for _ in range(repeat):
        runs.append((wall(args), CPU[0]))
    t, CPU[:] = min(runs)[0], [min(runs)[1]]
    return t


def main(argv=None) -> int:
    global ROOT, VEHICLE
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=ROOT.parent / "shared" / "data" / "real")
    ap.add_argument("--repeat", type=int, default=2, help="runs per case; the best is reported")
    ap.add_argument("--jobs", type=int, default=None, help="--jobs N for diagnose and calibrate (default: theirs)")
    ap.add_argument("--root", type=Path, default=None, help="the checkout to time (default: this one)")
    a = ap.parse_args(argv)
    if a.root is not None:
        ROOT = a.root.resolve()
        VEHICLE = ROOT / "configs" / "vehicle" / "crazyflie21.yaml"
    if a.jobs is not None:
        EXTRA[:] = ["--jobs", str(a.jobs)]
    nb, cp = a.data / "nanobench", a.data / "crazypad"
    if not nb.is_dir():
        raise SystemExit(f"no real flights at {a.data} (--data)")
    print(f"checkout {ROOT}; cores {os.cpu_count()}, load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}; "
          f"OMP/OPENBLAS threads as the CLI sets them (1); {' '.join(EXTRA) or 'default --jobs'}")
    tmp = Path(tempfile.mkdtemp(prefix="bench_real_"))
    flights = sorted(nb.glob("*.csv.gz"))
    cold = wall(["diagnose", str(flights[0]), "--vehicle", str(VEHICLE), "--json", str(tmp / "cold.json"),
                 "--quiet", *EXTRA])
    base = best(["--help"], a.repeat)
    print(f"first diagnosis of the run (may compile): {cold:.2f} s;  baseline `qball --help`: {base:.2f} s\n")
    print(f"{'qball diagnose (whole process)':52s} {'wall s':>7s} {'cpu s':>6s} {'x baseline':>10s} {'of target':>9s}")
    worst = 0.0
    for f in flights:
        t = best(["diagnose", str(f), "--vehicle", str(VEHICLE), "--json", str(tmp / "d.json"), "--quiet", *EXTRA],
                 a.repeat)
        worst = max(worst, t)
        print(f"  NanoBench {f.name:40s} {t:7.2f} {CPU[0]:6.2f} {t / base:10.1f} {t / TARGET_DIAGNOSE_S:9.0%}")
    for unit, folder, cls in (("E8", "motor_data", "add_weight_W1_near_M3_M4"),
                              ("E8", "controller_data", "cut_propeller_M3_2mm"),
                              ("E9", "controller_data", "cut_propeller_M3_2mm")):
        good = sorted((cp / folder / "normal_flight").glob(f"{unit}_log*"))
        f = sorted((cp / folder / cls).glob(f"{unit}_log*"))[0]
        t = best(["diagnose", str(f), "--vehicle", str(VEHICLE), "--baseline", *map(str, good),
                  "--json", str(tmp / "t.json"), "--quiet", *EXTRA], a.repeat)
        worst = max(worst, t)
        label = f"CrazyPAD {folder.split('_')[0]}/{cls[:12]}/{f.name} +{len(good)} good"
        print(f"  {label:50s} {t:7.2f} {CPU[0]:6.2f} {t / base:10.1f} {t / TARGET_DIAGNOSE_S:9.0%}")
    # a 120 s Qball-X4 flight (the simulator's; no Qball recording is public): scenario 2's height steps, seeded
    q = tmp / "qball_120s.csv"
    r = subprocess.run(QBALL + ["sim", "scenario2", "--duration", "120", "--seed", "1", "--out", str(q)], cwd=ROOT,
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"qball sim failed: {r.stderr.strip().splitlines()[-1:]}")
    t = best(["diagnose", str(q), "--json", str(tmp / "q.json"), "--quiet", *EXTRA], a.repeat)
    worst = max(worst, t)
    print(f"  {'Qball-X4 120 s (qball sim scenario2 --duration 120)':50s} {t:7.2f} {CPU[0]:6.2f} {t / base:10.1f} "
          f"{t / TARGET_DIAGNOSE_S:9.0%}")
    five = flights[:5]
    t = best(["calibrate", *map(str, five), "--vehicle", str(VEHICLE), "--out", str(tmp / "cal.yaml"), "--quiet",
             *EXTRA],
             a.repeat)
    print(f"\n{'qball calibrate, 5 flights (each left out once)':52s} {t:7.2f} {CPU[0]:6.2f} {t / base:10.1f} "
          f"{t / TARGET_CALIBRATE_S:9.0%}")
    print(f"\nworst diagnosis {worst:.2f} s (target {TARGET_DIAGNOSE_S:g} s); calibration {t:.2f} s "
          f"(target {TARGET_CALIBRATE_S:g} s); load average at the end {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
