"""Diagnosis speed: a 120 s recording at 200 Hz, from file to JSON and report.

    python bench/bench_diagnosis.py [--seconds 120] [--effect motor_gain_mismatch] [--keep DIR] [--no-discovery]

Flies the thesis' flight test 2 (`scenario2`, height steps with the Optitrack
height error on) stretched or cut to --seconds, with one more hidden effect
from the proof set, writes it as CSV, then times `read_recording`,
`diagnose` (progress on stderr) and `render_report`.  The target is 30 s for
the read and the diagnosis together; nothing here is asserted.  The diagnosis
is timed twice, with the discovery stage and without it (side by side, same
process; the target is a ratio of 1.5 at most), unless --no-discovery.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from sim.config import load_sim_config  # noqa: E402
from sim.control.gains import load_gains  # noqa: E402
from sim.diagnosis import diagnose, render_report  # noqa: E402
from sim.diagnosis.canonical import apply_effects  # noqa: E402
from sim.diagnosis.generate import fly, load_generator_config  # noqa: E402
from sim.mission import load_waypoint_mission  # noqa: E402
from sim.config import apply_overrides  # noqa: E402
from sim.readers import read_recording  # noqa: E402
from sim.recording import write_recording  # noqa: E402

TARGET_S = 30.0


def progress(frac: float, msg: str) -> None:
    print(f"\r  {100 * frac:5.1f} %  {msg[:60]:<60}", end="" if frac < 1 else "\n", file=sys.stderr, flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=120.0)
    ap.add_argument("--effect", default="motor_gain_mismatch", help="a case of configs/diagnosis/generator.yaml")
    ap.add_argument("--keep", default=None, metavar="DIR", help="keep the CSV, JSON and HTML here")
    ap.add_argument("--no-discovery", action="store_true", help="time the diagnosis without the discovery stage only")
    a = ap.parse_args(argv)
    case = next(c for c in load_generator_config().cases if c.name == a.effect)
    mission = load_waypoint_mission("scenario2")
    mission = apply_overrides(mission, {"duration_s": a.seconds}, "bench")
    sim = apply_effects(load_sim_config(), case.effects)
    t0 = time.perf_counter()
    rec = fly(mission, sim, load_gains(), seed=1)
    t_fly = time.perf_counter() - t0
    out = Path(a.keep) if a.keep else Path(tempfile.mkdtemp(prefix="bench_diag_"))
    out.mkdir(parents=True, exist_ok=True)
    path = write_recording(out / "bench.csv", rec.without_truth())
    t0 = time.perf_counter()
    rec2 = read_recording(path)
    t_read = time.perf_counter() - t0
    from sim.diagnosis.settings import load_settings, without_discovery
    off = without_discovery(load_settings())
    t0 = time.perf_counter()
    res_off = diagnose(rec2, progress=progress, name=path.name, settings=off)
    t_off = time.perf_counter() - t0
    t_diag = t_off
    res = res_off
    if not a.no_discovery:
        t0 = time.perf_counter()
        res = diagnose(rec2, progress=progress, name=path.name)
        t_diag = time.perf_counter() - t0
    t0 = time.perf_counter()
    page = render_report(res, rec2)
    t_rep = time.perf_counter() - t0
    if a.keep:
        import json
        (out / "bench.json").write_text(json.dumps(res, indent=2))
        (out / "bench.html").write_text(page)
    dur = rec2["t"][-1] - rec2["t"][0]
    print(f"recording: {dur:.0f} s at {len(rec2) / dur:.0f} Hz, {len(rec2)} rows, {len(rec2.names)} columns "
          f"(flown in {t_fly:.2f} s)")
    print(f"read CSV:        {t_read:6.2f} s")
    print(f"diagnose:        {t_diag:6.2f} s   (findings: {', '.join(f['effect'] for f in res['findings']) or 'none'})")
    print(f"read + diagnose: {t_read + t_diag:6.2f} s   target {TARGET_S:g} s")
    if not a.no_discovery:
        print(f"without discovery: {t_off:6.2f} s; with / without: {t_diag / t_off:.2f}  (target <= 1.5; "
              f"discovered: {', '.join(e['kind'] + ' ' + e['signal'] for e in res['discovered']) or 'none'})")
    print(f"HTML report:     {t_rep:6.2f} s   ({len(page) / 1e3:.0f} kB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
