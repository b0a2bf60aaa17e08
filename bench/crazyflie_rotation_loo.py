"""Real Crazyflie rotation, leave one flight out: the 0.5 s open-loop replay of every shared NanoBench flight.

For each flight: `qball calibrate` on the other known-good flights (never the held-out one; never B6, flown on a
depleted battery near the floor: shared/data/real/README.md), then the held-out flight's nominal replay against
that calibrated vehicle (what `qball diagnose FLIGHT --vehicle CAL.yaml --json` reports as
`nominal.replay.attitude_rmse_deg`), the same replays with the body rates held (no angular acceleration, for
scale), the replays with the start trim (`with_trim`) and with the trim drifting against the loop
(`with_trim_drift`, replay.py), and the calibrated inertia (x Foerster's, the vehicle file's; jzz after the yaw
gauge, calibrate.yaw_gauge, with the fitted jzz and the torque scale), motor time constants and search bounds hit.

    .venv/bin/python bench/crazyflie_rotation_loo.py [--flights B2_circle_slow_rep2 ...] [--json out.json]
        [--keep DIR] [--loop-time-constants-s 0.1 0.167 ...] [--trim-block-s 1.0] [--nanobench DIR]

One calibration per held-out flight (about 20-60 s each on a loaded machine).  Needs ../shared/data/real.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sim.config import CONFIG_DIR, apply_overrides, load_vehicle  # noqa: E402
from sim.diagnosis.calibrate import calibrate, calibrated_vehicle  # noqa: E402
from sim.diagnosis.pipeline import Context, load_vehicle_config  # noqa: E402
from sim.diagnosis.replay import run_replays  # noqa: E402
from sim.diagnosis.settings import load_settings  # noqa: E402
from sim.readers import read_recording  # noqa: E402

CF = CONFIG_DIR / "vehicle" / "crazyflie21.yaml"
NANOBENCH = ROOT.parent / "shared" / "data" / "real" / "nanobench"
FLIGHTS = ("B2_circle_slow_rep1", "B2_circle_slow_rep2", "B2_circle_slow_rep3", "B3_figure8_medium_rep1",
           "B5_helix_rep1", "B6_linear_ramp_rep1")
NOT_TRAINED = ("B6_linear_ramp_rep1",)     # depleted battery, never above 0.2 m: not a known-good flight
RATES_HELD_INERTIA = 1e6                    # inertia x this: no angular acceleration over the horizon


def replay(rec, cfg, st, trim_window_s: float = 0.0, loop_time_constant_s: float = 0.0) -> dict:
    """The nominal replays of rec against cfg; with `with_trim` when trim_window_s > 0 and `with_trim_drift` when
    loop_time_constant_s > 0 too (replay.py)."""
    st = st.model_copy(update={"replay": st.replay.model_copy(update={"trim_window_s": trim_window_s,
                                                                      "loop_time_constant_s": loop_time_constant_s})})
    ctx = Context(rec.without_truth(), cfg, st)
    r = run_replays(ctx.model, ctx.vocab, lambda t: ctx.vocab.nominal, [], st.replay)
    return {k: v for k, v in r.items() if not k.startswith("_")}


def rates_held(rec, cfg, st) -> float:
    v = cfg.vehicle
    big = {f"{a}_kgm2": getattr(v, f"{a}_kgm2") * RATES_HELD_INERTIA for a in ("jxx", "jyy", "jzz")}
    return replay(rec, apply_overrides(cfg, {"vehicle": big}, "rates held"), st)["attitude_rmse_deg"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", nargs="*", default=list(FLIGHTS), help="held-out flights (names without .csv.gz)")
    ap.add_argument("--json", type=Path, help="write the per-flight results here")
    ap.add_argument("--trim-windows-s", nargs="*", type=float, default=[1.0],
                    help="also replay with the vehicle's trim at each start taken over these windows (replay.py)")
    ap.add_argument("--loop-time-constants-s", nargs="*", type=float, default=None,
                    help="also replay with the trim drifting against the loop (with_trim_drift) at each of these "
                         "time constants, with the first trim window (default the settings file's)")
    ap.add_argument("--trim-block-s", type=float, default=None,
                    help="calibration.trim_block_s for the calibrations (default the settings file's)")
    ap.add_argument("--keep", type=Path, default=None,
                    help="keep each fold's calibrated vehicle file here (cf_without_<flight>.yaml) for later replays")
    ap.add_argument("--nanobench", type=Path, default=NANOBENCH,
                    help="the shared NanoBench flights (default ../shared/data/real/nanobench beside the checkout)")
    args = ap.parse_args(argv)
    if not args.nanobench.is_dir():
        print(f"real flights not found at {args.nanobench}", file=sys.stderr)
        return 2
    st = load_settings()
    if args.trim_block_s is not None:
        st = st.model_copy(update={"calibration": st.calibration.model_copy(update={"trim_block_s": args.trim_block_s})})
    veh = load_vehicle(CF)
    recs = {n: read_recording(args.nanobench / f"{n}.csv.gz", veh) for n in FLIGHTS}
    base = load_vehicle_config(CF)
    J0 = np.array([base.vehicle.jxx_kgm2, base.vehicle.jyy_kgm2, base.vehicle.jzz_kgm2])
    taus = args.loop_time_constants_s if args.loop_time_constants_s is not None else (
        [st.replay.loop_time_constant_s] if st.replay.loop_time_constant_s > 0 else [])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for h in args.flights:
            train = [n for n in FLIGHTS if n != h and n not in NOT_TRAINED]
            t0 = time.perf_counter()
            cal = calibrate([recs[n] for n in train], CF, names=train, settings=st, leave_one_out=False)
            out = (args.keep or Path(tmp)) / f"cf_without_{h}.yaml"
            out.parent.mkdir(parents=True, exist_ok=True)
            calibrated_vehicle(cal, CF, out)
            cfg = load_vehicle_config(out)
            J = np.array([cal.values["inertia_error"][a] for a in ("jxx", "jyy", "jzz")]) \
                if "inertia_error" in cal.values else J0
            omega = [cal.values["motor_lag_mismatch"][f"omega{i}"] for i in range(1, 5)] \
                if "motor_lag_mismatch" in cal.values else []
            row = {"held_out": h, "trained_on": train,
                   "replay_file": replay(recs[h], base, st)["attitude_rmse_deg"],
                   "replay": replay(recs[h], cfg, st),
                   "rates_held": rates_held(recs[h], cfg, st),
                   "replay_with_trim": {str(w): replay(recs[h], cfg, st, w)["with_trim"]["attitude_rmse_deg"]
                                        for w in args.trim_windows_s},
                   "replay_with_trim_drift": {str(c): replay(recs[h], cfg, st, args.trim_windows_s[0], c)
                                              ["with_trim_drift"]["attitude_rmse_deg"] for c in taus},
                   "inertia_x_foerster": (J / J0).round(3).tolist(),
                   "motor_tau_ms": [round(1000.0 / w, 1) for w in omega],
                   "yaw_torque_scale": round(cal.yaw["torque_scale"], 3) if cal.yaw else 1.0,
                   "jzz_fitted_x_foerster": round(cal.yaw["jzz_fitted_kgm2"] / J0[2], 3) if cal.yaw else None,
                   "at_bound": cal.at_bound, "vehicle": cal.vehicle,
                   "discovered": [t.get("feature", t) for t in (cal.discovered or {}).get("terms", [])],
                   "seconds": round(time.perf_counter() - t0, 1)}
            rows.append(row)
            print(f"{h:24s} replay {row['replay']['attitude_rmse_deg']:5.1f} deg (file {row['replay_file']:5.1f}, "
                  f"rates held {row['rates_held']:5.1f}), with trim {row['replay_with_trim']}, drift {row['replay_with_trim_drift']}, J x Foerster {row['inertia_x_foerster']} "
                  f"(yaw torque x {row['yaw_torque_scale']}, jzz fitted {row['jzz_fitted_x_foerster']}), "
                  f"tau {row['motor_tau_ms']} ms, bounds {row['at_bound']}, {row['vehicle']}, "
                  f"{row['seconds']} s", flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
