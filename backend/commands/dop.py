"""`qball dop`: motion-capture coverage and DOP (thesis chapter V) and camera placement.

    qball dop [map] [--cameras FILE] [--ideal] [--model M] [--heights 0.5,1.2] --out DIR --json OUT.json
    qball dop trajectory [exchange | FILE.csv | FILE.json | FILE.npz] [--cameras FILE] --out DIR --json OUT.json
    qball dop optimize --cameras-budget N [--keep-existing] --json OUT.json [--out DIR]

The action is an optional positional (default ``map``), so ``qball dop
--heights ...`` and ``qball dop optimize ...`` both work.  Negative heights
need the ``=`` form: ``--heights=-1,-2``.  Settings come from
``configs/cameras/dop_analysis.yaml`` (``--analysis`` to change).  Values are
parsed here, not by argparse, so a bad one is a one-line error (exit 2).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ACTIONS = ("map", "trajectory", "optimize")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "dop", help="motion-capture DOP maps, DOP along a path, camera placement",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    # no argparse `choices`: an unknown action is then a one-line UserError like every other bad value
    p.add_argument("action", nargs="?", default="map", metavar="ACTION",
                   help="map (default) | trajectory | optimize")
    p.add_argument("target", nargs="?", default=None,
                   help="trajectory only: 'exchange' (default) or a recording CSV / planned path JSON or NPZ")
    p.add_argument("--cameras", default=None, metavar="FILE", help="camera file (default configs/cameras/aseil.yaml)")
    p.add_argument("--analysis", default=None, metavar="FILE", help="analysis settings (default configs/cameras/dop_analysis.yaml)")
    p.add_argument("--ideal", action="store_true", help="ignore the cameras' field of view")
    p.add_argument("--model", default="pseudorange", metavar="M",
                   help="pseudorange (thesis, default) | bearing (triangulation) | pseudorange_clock (diagnostic)")
    p.add_argument("--heights", default=None, metavar="LIST", help="map heights, m, comma separated (default from the analysis file)")
    p.add_argument("--grid", default=None, metavar="N", help="map grid points per axis (default from the analysis file)")
    p.add_argument("--out", default=None, metavar="DIR", help="write figures (PNG) and data (NPZ, JSON) here")
    p.add_argument("--json", default=None, metavar="OUT.json", help="write the summary JSON here")
    p.add_argument("--no-figures", action="store_true", help="skip the PNGs (data only)")
    p.add_argument("--cameras-budget", default=None, metavar="N", help="optimize: total number of cameras")
    p.add_argument("--keep-existing", action="store_true", help="optimize: keep the --cameras set and add to it")
    p.add_argument("--sample-heights", default=None, metavar="LIST", help="optimize: override the objective's sample heights, m")
    p.set_defaults(func=run)


def _floats(text: str, what: str) -> list[float]:
    from backend.errors import UserError

    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise UserError(f"{what} must be comma-separated numbers, got {text!r}") from None
    if not vals or not all(abs(v) < 1e6 and v == v for v in vals):
        raise UserError(f"{what} must be comma-separated finite numbers, got {text!r}")
    return vals


def _positive_int(text: str, what: str) -> int:
    from backend.errors import UserError

    try:
        v = int(text)
    except (TypeError, ValueError):
        raise UserError(f"{what} must be an integer, got {text!r}") from None
    if v < 1:
        raise UserError(f"{what} must be >= 1, got {v}")
    return v


def _progress(msg: str) -> None:
    print(f"[dop optimize] {msg}", file=sys.stderr, flush=True)


def run(args) -> int:
    from backend.errors import UserError
    from sim.config import ConfigError
    from sim.dop import analysis
    from sim.dop.cameras import CameraArray
    from sim.dop.config import DEFAULT_CAMERA_FILE, load_analysis, load_camera_file
    from sim.dop.dop import MODELS
    from sim.dop.trajectory_io import TrajectoryError, load_trajectory

    if args.action not in ACTIONS:
        raise UserError(f"unknown action {args.action!r}; choose from {', '.join(ACTIONS)}")
    if args.model not in MODELS:
        raise UserError(f"--model must be one of {', '.join(MODELS)}, got {args.model!r}")
    if args.action != "optimize" and (args.cameras_budget is not None or args.keep_existing or args.sample_heights):
        raise UserError("--cameras-budget, --keep-existing and --sample-heights belong to 'qball dop optimize'")
    if args.action != "trajectory" and args.target is not None:
        raise UserError(f"unexpected argument {args.target!r} (only 'qball dop trajectory' takes a path)")
    cam_path = Path(args.cameras) if args.cameras else DEFAULT_CAMERA_FILE
    try:
        cfg = load_camera_file(cam_path)
        an = load_analysis(args.analysis)
    except ConfigError as e:  # one line even when a file has several bad fields
        lines = str(e).splitlines()
        more = f" (and {len(lines) - 1} more)" if len(lines) > 1 else ""
        raise UserError(lines[0] + more) from None
    cams = CameraArray.from_config(cfg)
    figs = not args.no_figures

    if args.action == "map":
        heights = _floats(args.heights, "--heights") if args.heights is not None else list(an.map.heights_m)
        grid = _positive_int(args.grid, "--grid") if args.grid is not None else None
        if grid is not None and grid < 2:
            raise UserError("--grid must be >= 2")
        summary = analysis.run_maps(cfg, cam_path, cams, an, heights, args.model, args.ideal, grid, args.out, figs)
        for h, st in summary["per_height"].items():
            print(f"z={h} m, over the flyable zone: tracked {st['tracked_fraction']:.3f}, PDOP median {_fmt(st['pdop_median'])}, "
                  f"HDOP {_fmt(st['hdop_median'])}, VDOP {_fmt(st['vdop_median'])}, PDOP max {_fmt(st['pdop_max'])}")
    elif args.action == "trajectory":
        target = args.target or "exchange"
        if target == "exchange":
            tracks = analysis.exchange_tracks(an)
        else:
            try:
                t, pts = load_trajectory(target)
            except TrajectoryError as e:
                raise UserError(str(e)) from None
            tracks = {Path(target).name: (t, pts)}
        summary = analysis.run_trajectory(cfg, cam_path, cams, an, tracks, target, args.model, args.ideal, args.out, figs)
        for name, st in summary["per_vehicle"].items():
            print(f"{name}: tracked {st['tracked_fraction']:.3f}, HDOP median {_fmt(st['hdop_median'])}, "
                  f"VDOP median {_fmt(st['vdop_median'])}, VDOP/HDOP {_fmt(st['vdop_hdop_ratio_min'])}.."
                  f"{_fmt(st['vdop_hdop_ratio_max'])}")
    else:
        if args.cameras_budget is None:
            raise UserError("optimize needs --cameras-budget N")
        budget = _positive_int(args.cameras_budget, "--cameras-budget")
        if args.keep_existing and budget <= len(cams):
            raise UserError(f"--keep-existing: budget {budget} must exceed the {len(cams)} cameras kept")
        if args.sample_heights:
            sh = _floats(args.sample_heights, "--sample-heights")
            an = an.model_copy(update={"placement": an.placement.model_copy(update={"sample_heights_m": sh})})
        if args.model != "pseudorange" or args.ideal:
            raise UserError("optimize uses the FOV-limited pseudorange objective; drop --model/--ideal")
        summary = analysis.run_optimize(cfg, cam_path, cams, an, budget, args.keep_existing, args.out, figs, _progress)
        b, a = summary["before"], summary["after"]
        key = next(k for k in a if k.startswith("pdop_p"))
        print(f"before ({len(cams)} cameras): tracked {b['tracked_fraction']:.3f}, {key} {_fmt(b[key])}; "
              f"after ({budget}): tracked {a['tracked_fraction']:.3f}, {key} {_fmt(a[key])}")
    if args.json:
        analysis.write_json(args.json, summary)
    return 0


def _fmt(v) -> str:
    return "n/a" if v is None else f"{v:.3g}"
