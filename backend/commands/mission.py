"""`qball mission export|import`: QGroundControl .plan files from and to this lab's missions (each kind's
mapping, sim/missions/<kind>.py; the waypoint kind's below).

  qball mission export NAME_OR_FILE --plan OUT.plan [--frame ned|enu]
  qball mission import IN.plan --out OUT.yaml [--name NAME] [--duration S] [--origin LAT,LON,ALT_M]

Local frames (MAV_FRAME_LOCAL_NED or LOCAL_ENU) map exactly to W (x North,
y West, z Up); a global frame (latitude, longitude) only with the lab's origin
declared (--origin).  Take-off (22), waypoints (16), timed holds (19) and the
mission's end map both ways: 21 NAV_LAND lands, 17 NAV_LOITER_UNLIM hovers on,
no end item follows the station's settings.  DO_* commands (camera, speed) are
dropped, each named; anything else that does not map is refused in one line
naming the item and the field (docs/spec/console.md, ".plan files").
"""
from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import yaml

from backend.errors import UserError

FRAME_CHOICES = {"ned": 1, "enu": 4}


def register(sub) -> None:
    p = sub.add_parser("mission", help="import and export QGroundControl .plan missions",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    msub = p.add_subparsers(dest="mission_command", metavar="ACTION")
    e = msub.add_parser("export", help="write a mission as a QGroundControl .plan (the kinds that map to one)")
    e.add_argument("mission", help="a name in configs/missions/ or a mission YAML/JSON file")
    e.add_argument("--plan", required=True, type=Path, metavar="OUT.plan", help="the .plan file to write")
    e.add_argument("--frame", choices=sorted(FRAME_CHOICES), default="ned",
                   help="local frame of the plan: ned (MAV_FRAME_LOCAL_NED, default) or enu (MAV_FRAME_LOCAL_ENU)")
    e.set_defaults(func=run_export)
    i = msub.add_parser("import", help="convert a QGroundControl .plan into a mission YAML")
    i.add_argument("plan", type=Path, metavar="IN.plan", help="the .plan file to read")
    i.add_argument("--out", required=True, type=Path, metavar="OUT.yaml", help="the mission file to write")
    i.add_argument("--name", default=None, help="mission name (default: the plan's, else the file name)")
    i.add_argument("--duration", type=float, default=None,
                   help="mission duration, s (default: the plan's, else estimated from legs at 0.3 m/s and holds)")
    i.add_argument("--origin", default=None, metavar="LAT,LON[,ALT_M]",
                   help="the lab's origin (W's 0, 0, 0) in degrees and metres above sea level: needed to read a plan "
                        "written in a global (latitude, longitude) frame")
    i.set_defaults(func=run_import)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _load_mission_doc(name_or_file: str) -> dict:
    from sim.config import read_yaml
    from sim.mission import resolve_mission_path

    path = resolve_mission_path(name_or_file)
    doc = read_yaml(path)
    if not isinstance(doc, dict):
        raise UserError(f"{path}: not a mission (expected a mapping)")
    from sim.missions import UnknownKind, kind_of
    try:
        kind = kind_of(doc)
        model = kind.model
    except (UnknownKind, ImportError) as e:
        raise UserError(f"{path}: field 'kind': {e}") from None
    if kind.no_plan is None:          # a kind that maps: validated (a kind that does not says why on export)
        from sim.config import validate
        doc = validate(model, doc, path).model_dump(mode="json")
    return doc


def run_export(args) -> int:
    from sim.missions.qgc_plan import PlanError
    from sim.missions import mission_to_plan

    doc = _load_mission_doc(args.mission)
    try:
        plan = mission_to_plan(doc, FRAME_CHOICES[args.frame])
    except PlanError as e:
        raise UserError(f"{args.mission}: {e}") from None
    _write(args.plan, json.dumps(plan, indent=2) + "\n")
    print(f"wrote {args.plan} ({len(plan['mission']['items'])} items, MAV_FRAME_LOCAL_{args.frame.upper()})")
    return 0


def run_import(args) -> int:
    from sim.missions.qgc_plan import PlanError, parse_plan_text
    from sim.missions import convert_plan
    from sim.config import validate
    from sim.missions import plan_kind

    if args.duration is not None and not args.duration > 0:
        raise UserError(f"--duration must be > 0 (got {args.duration})")
    try:
        text = args.plan.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise UserError(f"{args.plan}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise UserError(f"{args.plan}: cannot read: {e}") from None
    try:
        origin = None if args.origin is None else _origin(args.origin)
        plan = parse_plan_text(text)
        extra = plan.get("qball") if isinstance(plan, dict) and isinstance(plan.get("qball"), dict) else {}
        name = args.name or extra.get("name") or _name_from(args.plan)
        doc, notes = convert_plan(plan, name, args.duration, origin)
    except PlanError as e:
        raise UserError(f"{args.plan}: {e}") from None
    kind = plan_kind(plan)
    validate(kind.model, doc, args.plan)      # one-line ConfigError naming the field if a value is off
    _write(args.out, yaml.safe_dump(doc, sort_keys=False))
    for note in notes:
        print(f"note: {note}")
    ends = {True: "lands at the end", False: "hovers at the end until landed",
            None: "ends as the station's settings say"}[doc["land_at_end"]]
    print(f"wrote {args.out} (mission '{name}', {kind.summary(doc)}, {ends}"
          + (f"; {len(notes)} item(s) dropped" if notes else "") + ")")
    return 0


def _origin(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(v) for v in text.split(","))
    except ValueError:
        raise UserError(f"--origin: '{text}' is not LAT,LON[,ALT_M] (numbers, comma-separated)") from None


def _name_from(path: Path) -> str:
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", path.stem).strip("._-")
    return stem or "imported_plan"


def _write(path: Path, text: str) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    except OSError as e:
        raise UserError(f"{path}: cannot write: {e.strerror or e}") from None
