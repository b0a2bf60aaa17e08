"""`qball plan MISSION [--json OUT.json] [--out DIR]`: plan an IDVD mission file.

MISSION is a path or the name of a file in configs/missions/ (``kind: idvd``).
--json writes the report (feasible, solve_time_s, min_clearance_m, max_tilt_deg,
arrival_time_s, desired_time_s, cost terms, margins, per-vehicle details);
--out writes the figures (PNG) and each vehicle's 200 Hz reference as CSV
(mission clock: the hover before the manoeuvre included).
Exit status: 0 feasible, 1 planned but infeasible (the reason is printed), 2 bad input.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from backend.errors import UserError
from backend.commands.common import add_vehicle_options, add_zone_option, check_zone
from sim.config import ConfigError, load_sim_config


def register(subparsers) -> None:
    p = subparsers.add_parser("plan", help="plan an IDVD optimal trajectory for a mission file",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mission", help="mission file path, or a name in configs/missions/")
    p.add_argument("--json", metavar="OUT.json", help="write the report as JSON")
    p.add_argument("--out", metavar="DIR", help="write figures (PNG) and the 200 Hz reference (CSV) into DIR")
    add_vehicle_options(p, gains=False)
    add_zone_option(p)
    p.add_argument("--include-reference", action="store_true", help="also put the 200 Hz reference arrays in the JSON")
    p.set_defaults(func=run)


def _writable_dir(path: str, option: str = "--out") -> Path:
    d = Path(path)
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise UserError(f"{option} {path}: cannot create directory: {e.strerror or e}") from None
    return d


def run(args) -> int:
    # imported here so that `qball --help` stays fast (numba compiles on first use)
    from sim.planning import load_mission, plan_mission, write_reference_csv

    try:
        mission = load_mission(args.mission)
        cfg = load_sim_config(args.config, vehicle=args.vehicle_file)
    except ConfigError as e:
        # one line per error in sim.config; the CLI prints one line in all
        raise UserError("; ".join(line.strip() for line in str(e).splitlines() if line.strip())) from None
    check_zone(args, mission)
    json_path = Path(args.json) if args.json else None
    if json_path is not None:
        if json_path.is_dir():
            raise UserError(f"--json {args.json}: is a directory, expected a file name")
        _writable_dir(str(json_path.parent), "--json")
    out_dir = _writable_dir(args.out) if args.out else None

    result = plan_mission(mission, cfg)
    for ref in result.references().values():
        check_zone(args, mission, path=ref.position, what="the plan of")
    r = result.report
    if json_path is not None:
        try:
            json_path.write_text(result.to_json(include_reference=args.include_reference))
        except OSError as e:
            raise UserError(f"--json {args.json}: cannot write: {e.strerror or e}") from None
    if out_dir is not None:
        from sim.planning.figures import write_all

        written = write_all(result, out_dir)
        for name, ref in result.references(with_hover=True).items():
            written.append(write_reference_csv(ref, out_dir / f"reference_{name}.csv"))
        print(f"wrote {len(written)} files to {out_dir}")
    clear = r["min_clearance_m"]
    print(f"{mission.name}: {'feasible' if r['feasible'] else 'INFEASIBLE'}; solve {r['solve_time_s'] * 1e3:.1f} ms, "
          f"arrival {r['arrival_time_s']:.2f} s (desired {r['desired_time_s']:.2f} s), "
          f"{_clearance_words(clear, r.get('min_gap_to_obstacle_m'))}, max tilt {r['max_tilt_deg']:.2f} deg "
          f"(limit {r['tilt_limit_deg']:.1f})")
    if not r["feasible"]:
        print(f"infeasible: {r['infeasible_reason']}")
        return 1
    return 0


def _clearance_words(margin, gap) -> str:
    """The planner's min_clearance_m is the margin beyond the safe zone (the vehicle's radius plus the
    mission's clearance margin around each obstacle), not the distance to the obstacle: say which."""
    if margin is None:
        return "no obstacles"
    words = f"{margin:.3f} m to spare beyond the safe zone (vehicle radius + clearance margin)"
    return words + (f", closest approach to an obstacle's surface {gap:.3f} m" if gap is not None else "")
