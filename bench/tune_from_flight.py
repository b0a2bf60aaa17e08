"""Gains from a flight, the proof of docs/experiments/control.md "Gains from a flight": fly, tune, fly again, same seed.

    python bench/tune_from_flight.py [--out DIR] [--seed 1]

Three vehicles, each flown through `qball sim scenario1` with its shipped gains: the Qball-X4 as its file says,
a Qball-X4 16 % heavier with 50 % more inertia and motors 40 % slower than its file (hidden physics of the
simulator: the flight software keeps the file), and the Crazyflie 2.1.  Each recording goes through
`qball tune` against the vehicle's file, and the same mission is flown again with the proposed gains and the
same seed.  Prints a markdown table (tracking and the position loop's margins on the file and on the vehicle as
it really is) and writes the heavy unit's ground tracks and step responses into DIR.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

HEAVY = """vehicle: {{include: {root}/configs/vehicle/qball_x4.yaml}}
environment:
  mass_error: {{enabled: true, mass_kg: 1.624}}
  inertia_error: {{enabled: true, jxx: 0.045, jyy: 0.045, jzz: 0.06}}
  motor_lag_mismatch: {{enabled: true, omega_rad_s: [9.0, 9.0, 9.0, 9.0]}}
"""


def qball(*args) -> None:
    subprocess.run([sys.executable, "-m", "backend.cli", *map(str, args)], check=True, cwd=ROOT,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "tune_from_flight")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    out = a.out
    out.mkdir(parents=True, exist_ok=True)
    (out / "heavy.yaml").write_text(HEAVY.format(root=ROOT))
    from sim.config import load_sim_config, load_vehicle
    from sim.control.gains import gains_for, load_gains
    from sim.control.stability import loop_margins
    from sim.control.tuning import plant_vehicle

    cases = [("Qball-X4 as its file", "configs/vehicle/qball_x4.yaml", None),
             ("Qball-X4 +16 % mass, +50 % inertia, motors -40 %", "configs/vehicle/qball_x4.yaml", out / "heavy.yaml"),
             ("Crazyflie 2.1 as its file", "configs/vehicle/crazyflie21.yaml", None)]
    rows = []
    for i, (label, vfile, cfg) in enumerate(cases):
        fly = ["--vehicle", vfile] + (["--config", cfg] if cfg else [])
        shipped, tuned, gains = out / f"case{i}_shipped.csv.gz", out / f"case{i}_tuned.csv.gz", out / f"case{i}_gains.yaml"
        qball("sim", "scenario1", "--out", shipped, "--seed", a.seed, *fly)
        qball("tune", shipped, "--vehicle", vfile, "--out", gains, "--json", out / f"case{i}_tune.json", "--quiet")
        qball("sim", "scenario1", "--out", tuned, "--seed", a.seed, "--gains", gains, *fly)
        m0 = json.loads((out / f"case{i}_shipped.metrics.json").read_text())
        m1 = json.loads((out / f"case{i}_tuned.metrics.json").read_text())
        v = load_vehicle(ROOT / vfile)
        truth = plant_vehicle(load_sim_config(cfg, vehicle=None if cfg else ROOT / vfile))
        g0, g1 = gains_for(v), load_gains(gains)

        def pos(g, plant):
            m = next(x for x in loop_margins(g, v, plant) if x.name.startswith("position loop x"))
            return f"{m.phase_margin_deg:.1f} deg / {m.gain_margin_db:.1f} dB" if m.stable else "unstable"
        rows.append((label, m0["rms_cross_track_error_m"], m1["rms_cross_track_error_m"], m0["max_cross_track_error_m"],
                     m1["max_cross_track_error_m"], pos(g0, None), pos(g1, None), pos(g0, truth), pos(g1, truth)))
    print("| vehicle | RMS cross-track shipped -> tuned, mm | max shipped -> tuned, mm | position loop on the file, "
          "shipped -> tuned | on the vehicle as it is, shipped -> tuned |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {1000 * r[1]:.1f} -> {1000 * r[2]:.1f} ({r[2] / r[1]:.2f}x) | {1000 * r[3]:.1f} -> "
              f"{1000 * r[4]:.1f} ({r[4] / r[3]:.2f}x) | {r[5]} -> {r[6]} | {r[7]} -> {r[8]} |")
    _tracks(out)
    from backend.tuning import step_plot
    step_plot(json.loads((out / "case1_tune.json").read_text()), out / "tune_steps_heavy.png")
    print(f"figures: {out / 'tune_tracks_heavy.png'}, {out / 'tune_steps_heavy.png'}")
    return 0


def _tracks(out: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from sim.readers import read_recording

    fig, ax = plt.subplots(figsize=(5, 5))
    for name, style, label in (("case1_shipped", "C3-", "shipped gains"), ("case1_tuned", "C0-", "tuned gains")):
        r = read_recording(out / f"{name}.csv.gz")
        ax.plot(r["mocap_y"], r["mocap_x"], style, lw=0.8, label=label)
    ax.plot([0, 0, -1], [0, -1, -1], "k--", lw=0.8, label="commanded path")
    ax.set_xlabel("y, m (W)")
    ax.set_ylabel("x, m (W)")
    ax.invert_xaxis()
    ax.set_aspect("equal")
    ax.legend(fontsize=8)
    ax.set_title("scenario 1, heavy unit (+16 % mass, +50 % inertia, motors -40 %), seed 1", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "tune_tracks_heavy.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
