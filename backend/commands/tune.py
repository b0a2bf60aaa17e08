"""`qball tune REC [REC ...] --vehicle BASE --out GAINS.yaml [--json OUT] [--controller quanser|pid|lqr] [--targets FILE]`.

Gains from a flight: identifies the vehicle from the recordings with `qball calibrate` (measured columns only),
designs each loop to the targets of configs/tuning/targets.yaml on the identified vehicle (margins, crossover,
then the position gains by their predicted tracking in a simulated flight), prints current against proposed
(margins, crossover, predicted step response per loop, predicted tracking) and writes a gains file that
`qball sim --gains`, the REST API and the console take.  A loop the flights did not excite is named, with why,
and keeps its gains.  Nothing is applied to a vehicle.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from backend.errors import UserError


def register(subparsers) -> None:
    p = subparsers.add_parser("tune", help="propose gains for the vehicle that flew these recordings",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recordings", nargs="+", metavar="REC", help="flights of the vehicle (recording files)")
    p.add_argument("--vehicle", required=True, type=Path, metavar="BASE", help="the vehicle file the station flies with")
    p.add_argument("--out", required=True, type=Path, metavar="GAINS.yaml", help="the proposed gains file")
    p.add_argument("--gains", type=Path, default=None, metavar="FILE",
                   help="the gains in force (default the vehicle file's gains_file)")
    p.add_argument("--json", type=Path, default=None, metavar="OUT.json", help="the whole report as JSON")
    p.add_argument("--controller", choices=["quanser", "pid", "lqr"], default=None,
                   help="controller structure to design (default the gains file's)")
    p.add_argument("--targets", type=Path, default=None, metavar="FILE",
                   help="design targets (default configs/tuning/targets.yaml)")
    p.add_argument("--plot", type=Path, default=None, metavar="PNG",
                   help="step responses flown against predicted (default GAINS_steps.png beside --out)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def run(args) -> int:
    from backend.commands.diagnose import _Progress
    from backend.tuning import TuneError, tune_from_recordings

    if args.out.suffix not in (".yaml", ".yml"):
        raise UserError(f"--out {args.out}: expected a .yaml file name")
    for p in args.recordings:
        if not Path(p).is_file():
            raise UserError(f"{p}: no such recording")
    show = _Progress(args.quiet, "tune")
    try:
        res = tune_from_recordings([Path(p) for p in args.recordings], args.vehicle, args.gains, args.targets,
                                   args.controller, progress=show)
    except TuneError as e:
        raise UserError(str(e)) from None
    finally:
        show.close()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(res["gains_yaml"])
    rep = res["report"]
    from backend.tuning import step_plot
    plot = step_plot(rep, args.plot or args.out.with_name(args.out.stem + "_steps.png"))
    print_report(rep)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rep, indent=2))
    print(f"wrote {args.out}, {plot}" + (f", {args.json}" if args.json else ""))
    return 0


def _f(v, fmt="{:.3g}") -> str:
    return "-" if v is None else fmt.format(v)


def print_report(rep: dict) -> None:
    fit = rep["identified"]["fitted"]
    print("identified: " + "; ".join(f"{e} " + ", ".join(f"{k} = {v:.4g}" for k, v in vals.items())
                                     for e, vals in fit.items()))
    if not rep["identified"]["validated_out_of_sample"]:
        print("  (one flight: the identification is not validated on a held-out flight; give two or more)")
    for d in rep["decisions"]:
        print(f"{d['loop']:9s} {'TUNED' if d['tuned'] else 'kept '}  {d['why']}")
    print(f"\n{'loop':34s} {'PM deg':>15s} {'GM dB':>13s} {'wc rad/s':>13s} {'rise s':>13s} {'overshoot %':>13s} "
          f"{'settle s':>13s}")
    for a, b in zip(rep["loops"]["current"], rep["loops"]["proposed"]):
        cells = [f"{_f(a[k], fmt)} > {_f(b[k], fmt)}" for k, fmt in (
            ("phase_margin_deg", "{:.1f}"), ("gain_margin_db", "{:.1f}"), ("crossover_rad_s", "{:.2f}"),
            ("rise_s", "{:.2f}"), ("overshoot_pct", "{:.0f}"), ("settling_s", "{:.2f}"))]
        print(f"{a['loop'][:34]:34s} " + " ".join(f"{c:>13s}" for c in cells[:1]) + "  "
              + " ".join(f"{c:>13s}" for c in cells[1:]))
    pr = rep["prediction"]
    print(f"\npredicted {pr['mission']} (seed {pr['seed']}) on the identified vehicle: cross-track RMS "
          f"{_f(pr['current']['rms_cross_track_m'], '{:.4f}')} -> {_f(pr['proposed']['rms_cross_track_m'], '{:.4f}')} m, "
          f"max {_f(pr['current']['max_cross_track_m'], '{:.4f}')} -> {_f(pr['proposed']['max_cross_track_m'], '{:.4f}')} m")
    if rep["changes"]:
        print("changes: " + ", ".join(f"{k} {v['current']:.4g} -> {v['proposed']:.4g}" for k, v in rep["changes"].items()))
    else:
        print("no change proposed")
    for rec_name, axes in rep["step_response"]["flown"].items():
        for axis, e in axes.items():
            if "why" in e:
                print(f"step response {axis} ({rec_name}): {e['why']}")
    for e in rep["interlocks"]:
        print(f"the station would refuse: {e}")
    sys.stdout.flush()
