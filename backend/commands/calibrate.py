"""`qball calibrate REC [REC ...] --vehicle BASE --out VEHICLE.yaml [--json OUT.json]`: a vehicle's own parameters.

Fits mass, per-rotor thrust gains and motor lags, drag, thrust onset, the motion
capture's delay and the IMU's offsets jointly over known-good flights, prints a
leave-one-flight-out validation table (held-out residual of each flight with
the nominal vehicle and with the vehicle calibrated on the other flights), and
writes a vehicle file that `--vehicle` takes.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from backend.errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser("calibrate", help="fit a vehicle's own parameters from known-good flights",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recordings", nargs="+", metavar="REC", help="known-good flights (recording files)")
    p.add_argument("--vehicle", required=True, type=Path, metavar="BASE", help="the vehicle file to start from")
    p.add_argument("--out", required=True, type=Path, metavar="VEHICLE.yaml", help="the calibrated vehicle file")
    p.add_argument("--validate", nargs="+", type=Path, default=[], metavar="REC",
                   help="other flights of the vehicle, not fitted: each is evaluated with the calibration")
    p.add_argument("--json", type=Path, default=None, metavar="OUT.json", help="the fit and its validation as JSON")
    p.add_argument("--mass-kg", type=float, default=None, metavar="KG",
                   help="the vehicle's weighed mass, held in the fit (default the vehicle file's): flights measure "
                        "thrust / mass, not each alone")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    from backend.commands.diagnose import add_jobs_option

    add_jobs_option(p)
    p.set_defaults(func=run)


def _read(path: Path, vehicle: Path):
    """One known-good flight in any format the readers know (sim/readers/), its rotors mapped by the vehicle."""
    from backend.recording_input import read_for_diagnosis
    from sim.config import load_vehicle

    rec, _ = read_for_diagnosis(path, load_vehicle(vehicle), path.name)
    return rec


def run(args) -> int:
    from sim.config import ConfigError
    from sim.diagnosis.calibrate import calibrate, calibrated_vehicle
    from sim.diagnosis.signals import DiagnosisError
    from sim.recording import RecordingError

    from backend.commands.diagnose import _Progress, fit_pool

    paths = [Path(r) for r in args.recordings]
    if args.out.suffix not in (".yaml", ".yml"):
        raise UserError(f"--out {args.out}: expected a .yaml file name")
    show = _Progress(args.quiet, "calibrate")
    try:
        with fit_pool(args) as pool:      # its workers start while the flights read
            recs = [_read(p, args.vehicle) for p in paths]
            held = [_read(p, args.vehicle) for p in args.validate]
            cal = calibrate(recs, args.vehicle, names=[p.name for p in paths], progress=show, validate=held,
                            validate_names=[p.name for p in args.validate], mass_kg=args.mass_kg, pool=pool)
    except (RecordingError, DiagnosisError, ConfigError) as e:
        raise UserError(str(e).splitlines()[0]) from None
    finally:
        show.close()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    written = calibrated_vehicle(cal, args.vehicle, args.out)
    _print_table(cal)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"fitted": cal.values, "vehicle": cal.vehicle, "held": cal.held,
                                         "at_bound": cal.at_bound,
                                         "effects": cal.effects, "discovered": cal.discovered,
                                         "skipped": cal.skipped,
                                         "flights": cal.flights, "validation": cal.validation,
                                         "written": [str(p) for p in written]}, indent=2))
    print(f"wrote {', '.join(str(p) for p in written)}")
    return 0


def _print_table(cal) -> None:
    print("fitted on all flights: " + "; ".join(
        [f"{e} " + ", ".join(f"{k} = {v:.4g}" for k, v in vals.items()) for e, vals in cal.values.items()]
        + [f"vehicle {k} = {v:.4g}" for k, v in cal.vehicle.items()]))
    for e, why in cal.skipped.items():
        print(f"not fitted: {e} ({why})")
    if cal.at_bound:
        print(f"on a search bound: {', '.join(cal.at_bound)} (the flights push them past the effect's "
              f"range: the model lacks something these flights show; read those values as limits, not estimates)")
    for t in (cal.discovered or {}).get("terms", []):
        print(f"discovered (written to the vehicle file): {t['signal']} ~ {t['coefficient']:.4g} {t['feature']}: "
              f"{t['physics']}")
    for sensor, lag in (cal.discovered or {}).get("lowpass_s", {}).items():
        print(f"discovered: the {sensor} lags the commands by {1000 * lag:.1f} ms (written as its low-pass)")
    if "mass_kg" in cal.held:
        print(f"held: mass {cal.held['mass_kg']:.4g} kg ({cal.held['why']})")
    print("held-out validation (each flight with the vehicle fitted on the others):")
    print(f"  {'flight':28s} {'signal group':14s} {'nominal':>10s} {'calibrated':>11s}")
    for v in cal.validation:
        for g, nom in v["nominal"].items():
            cal_v = v["calibrated_on_others"].get(g)
            print(f"  {v['flight'][:28]:28s} {g:14s} {nom:10.4g} {cal_v:11.4g}")
    sys.stdout.flush()
