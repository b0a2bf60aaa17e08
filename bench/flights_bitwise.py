"""Seeded flights, saved whole and compared bit for bit: does a change make anything fly differently?

    python bench/flights_bitwise.py save DIR [--root TREE]   # before the change: log arrays and recordings
    python bench/flights_bitwise.py compare DIR              # after it: bit-identical arrays, same recordings

--root flies another source tree's `sim` (e.g. `git worktree add /tmp/base main`); a vehicle file that tree
does not have is skipped (and then missing from the comparison, which says so).

Flights: scenarios 1-4 (`qball sim`'s path, sim/scenario.py fly_mission) with seeds 0 and 7, a hover of
the Crazyflie and of the hexarotor (configs/vehicle/), and 1,500 single Flight.tick() calls (the server's
path).  The recordings are compared line by line except the `started` time; arrays by their bits (NaN and
-0.0 included).  Exit status 1 on any difference.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ("scenario1", "scenario2", "scenario3", "scenario4")
SEEDS = (0, 7)
HOVERS = {"crazyflie": "crazyflie21.yaml", "hexarotor": "hexarotor.yaml"}


def _array(rec) -> np.ndarray:
    return np.column_stack([rec[n] for n in rec.names])


def fly(out: Path) -> None:
    from sim.config import CONFIG_DIR, load_sim_config
    from sim.flight import Flight
    from sim.guidance.waypoints import Waypoint
    from sim.mission import load_waypoint_mission
    from sim.scenario import fly_mission

    out.mkdir(parents=True, exist_ok=True)
    columns = {}
    for sc in SCENARIOS:
        for seed in SEEDS:
            key = f"{sc}_{seed}"
            res = fly_mission(load_waypoint_mission(sc), seed=seed, out_csv=out / f"{key}.csv")
            np.save(out / f"{key}.npy", _array(res.recording))
            columns[key] = res.recording.names
    for key, file in HOVERS.items():
        if not (CONFIG_DIR / "vehicle" / file).exists():
            print(f"{key}: no configs/vehicle/{file} in this tree, not flown", file=sys.stderr)
            continue
        sim = load_sim_config(vehicle=CONFIG_DIR / "vehicle" / file)
        res = fly_mission(load_waypoint_mission("hover"), sim, seed=3, duration_s=8.0, out_csv=out / f"{key}.csv")
        np.save(out / f"{key}.npy", _array(res.recording))
        columns[key] = res.recording.names
    f = Flight(seed=5, waypoints=[Waypoint(0.3, 0.2, 0.8)])
    f.set_input("throttle", 1.0)
    np.save(out / "ticks.npy", np.array([f.tick() for _ in range(1500)]))
    columns["ticks"] = f.columns
    (out / "columns.json").write_text(json.dumps(columns))


def _lines(path: Path) -> list[str]:
    return [x for x in path.read_text().splitlines() if "started" not in x]


def compare(before: Path) -> bool:
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        now = Path(tmp)
        fly(now)
        ok = True
        for f in sorted(now.glob("*.npy")):
            if not (before / f.name).exists():
                print(f"{f.stem:16s} {'':14s} not in {before}: not compared")
                continue
        for f in sorted(before.glob("*.npy")):
            a, b = np.load(f), np.load(now / f.name)
            same = a.shape == b.shape and np.array_equal(a.view(np.uint64), b.view(np.uint64))
            ok &= same
            print(f"{f.stem:16s} {str(a.shape):14s} {'bit-identical' if same else 'DIFFERENT'}")
        for f in sorted(before.glob("*.csv")):
            same = _lines(f) == _lines(now / f.name)
            ok &= same
            print(f"{f.stem:16s} recording      {'identical' if same else 'DIFFERENT'}")
        old, new = json.loads((before / "columns.json").read_text()), json.loads((now / "columns.json").read_text())
        same = all(new.get(k) == v for k, v in old.items())
        ok &= same
        print(f"{'columns':16s} {'':14s} {'identical' if same else 'DIFFERENT'}")
    print("all identical" if ok else "DIFFERENCES")
    return ok


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    root = ROOT
    if "--root" in argv:
        i = argv.index("--root")
        root = Path(argv[i + 1]).resolve()
        del argv[i:i + 2]
    if len(argv) != 2 or argv[0] not in ("save", "compare"):
        print(__doc__, file=sys.stderr)
        return 2
    sys.path.insert(0, str(root))
    if argv[0] == "save":
        fly(Path(argv[1]))
        return 0
    return 0 if compare(Path(argv[1])) else 1


if __name__ == "__main__":
    sys.exit(main())
