"""`qball sim SCENARIO`: fly a mission in the simulator; write recording.csv, metrics.json and figures
(`--out DIR`), or just the recording as the file named (`--out NAME.csv`: plain CSV; `NAME.csv.gz`)."""
from __future__ import annotations

import json
from pathlib import Path

from backend.errors import UserError
from backend.commands.common import add_vehicle_options, add_zone_option, check_zone, load_sim


def register(sub) -> None:
    p = sub.add_parser("sim", help="fly a mission in the simulator (hover, scenario1..4, or a mission file)",
                       description="Fly a mission in the 6DOF simulator and write DIR/recording.csv "
                                   "(recording.md format, with true_ columns), DIR/metrics.json and figures.")
    p.add_argument("scenario", help="hover, scenario1, scenario2, scenario3, scenario4, idvd_obstacle, "
                                    "or a mission YAML file of any kind (sim/missions/)")
    p.add_argument("--out", required=True, type=Path,
                   help="output folder (recording.csv, metrics.json, figures); or a recording file: NAME.csv "
                        "(plain CSV, recording.md) or NAME.csv.gz, with NAME.metrics.json beside it and no figures")
    p.add_argument("--seed", type=int, default=0, help="seed of every random generator (default 0)")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the mission's)")
    add_vehicle_options(p)
    add_zone_option(p)
    p.add_argument("--controller", choices=["quanser", "pid"], default=None, help="override the gains file's controller")
    p.add_argument("--follower", choices=["pid", "so3"], default="pid",
                   help="trajectory follower (the kinds flown as a planned reference, e.g. idvd)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=run)


RECORDING_SUFFIXES = (".csv.gz", ".csv")


def _file_target(out: Path) -> str | None:
    """The recording suffix `out` asks for (a file, not a folder), or None."""
    return next((suf for suf in RECORDING_SUFFIXES if out.name.lower().endswith(suf)), None)


def run(args) -> int:
    suffix = _file_target(args.out)
    if suffix is None:
        return _fly(args, args.out, figures=not args.no_figures)
    if args.out.is_dir():
        raise UserError(f"--out {args.out} is a folder; name a new recording file or the folder without {suffix}")
    import shutil
    import tempfile

    args.out.parent.mkdir(parents=True, exist_ok=True)
    stem = args.out.name[: -len(suffix)]
    work = Path(tempfile.mkdtemp(prefix=f".{stem}-", dir=args.out.parent))
    try:
        rc = _fly(args, work, figures=False, quiet=True)
        # recording.csv is the (first) vehicle's; recording_NAME.csv another vehicle's (an IDVD mission)
        written = {}
        for rec in sorted(work.glob("recording*.csv")):
            extra = rec.stem[len("recording"):]
            target = args.out if not extra else args.out.with_name(f"{stem}{extra}{suffix}")
            _place(rec, target, gz=suffix == ".csv.gz")
            written[rec.name] = str(target)
        metrics = args.out.with_name(f"{stem}.metrics.json")
        shutil.move(str(work / "metrics.json"), metrics)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(json.dumps({"recording": str(args.out), **({"recordings": list(written.values())} if len(written) > 1 else {}),
                      "metrics": str(metrics), **_summary(json.loads(metrics.read_text()))}))
    return rc


def _place(src: Path, target: Path, gz: bool) -> None:
    """Move the plain CSV the flight wrote to `target`, gzip-compressed when the name asks for .csv.gz."""
    import gzip
    import os
    import shutil

    if not gz:
        os.replace(src, target)
        return
    tmp = target.with_name(target.name + ".part")
    with open(src, "rb") as f, open(tmp, "wb") as raw, gzip.GzipFile(target.name[:-3], "wb", fileobj=raw) as g:
        shutil.copyfileobj(f, g)
    os.replace(tmp, target)


def _summary(metrics: dict) -> dict:
    return {k: metrics[k] for k in ("max_cross_track_error_m", "all_steps_settled", "realtime_factor",
                                    "tracking_rms_m") if k in metrics}


def _fly(args, out: Path, figures: bool, quiet: bool = False) -> int:
    from sim.config import apply_overrides, read_yaml
    from sim.mission import resolve_mission_path
    from sim.missions import UnknownKind, kind_of

    if args.duration is not None and not args.duration > 0:
        raise UserError(f"--duration must be > 0 (got {args.duration})")
    from backend.firstrun import compile_with_progress

    compile_with_progress("qball sim")     # a first run: one progress line while the flight loop compiles
    sim, gains = load_sim(args)
    if args.controller:
        gains = apply_overrides(gains, {"controller": args.controller}, "--controller")
    path = resolve_mission_path(args.scenario)
    try:
        kind = kind_of(read_yaml(path))
        mission = kind.load(path)
    except UnknownKind as e:
        raise UserError(f"{path}: field 'kind': {e}") from None
    except ImportError:
        raise UserError(f"{path}: {read_yaml(path).get('kind')} missions need the planner (sim/planning), not "
                        "installed in this build") from None
    check_zone(args, mission)
    metrics = kind.fly(mission, path, out, seed=args.seed, sim=sim, gains=gains, duration_s=args.duration,
                       follower=args.follower, figures=figures)
    if not quiet:
        print(json.dumps({"out": str(out), **_summary(metrics)}))
    return 0
