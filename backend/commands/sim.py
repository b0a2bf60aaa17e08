"""`qball sim SCENARIO`: fly a mission in the simulator; write recording.csv, metrics.json and figures."""
from __future__ import annotations

import json
from pathlib import Path

from backend.cli import UserError
from backend.commands.common import add_vehicle_options, add_zone_option, check_zone, load_sim


def register(sub) -> None:
    p = sub.add_parser("sim", help="fly a mission in the simulator (hover, scenario1..4, or a mission file)",
                       description="Fly a mission in the 6DOF simulator and write DIR/recording.csv "
                                   "(recording.md format, with true_ columns), DIR/metrics.json and figures.")
    p.add_argument("scenario", help="hover, scenario1, scenario2, scenario3, scenario4, idvd_obstacle, "
                                    "or a mission YAML file")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--seed", type=int, default=0, help="seed of every random generator (default 0)")
    p.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the mission's)")
    add_vehicle_options(p)
    add_zone_option(p)
    p.add_argument("--controller", choices=["quanser", "pid"], default=None, help="override the gains file's controller")
    p.add_argument("--follower", choices=["pid", "so3"], default="pid", help="trajectory follower (IDVD missions)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=run)


def run(args) -> int:
    from sim.config import apply_overrides, read_yaml
    from sim.mission import load_waypoint_mission, resolve_mission_path

    if args.duration is not None and not args.duration > 0:
        raise UserError(f"--duration must be > 0 (got {args.duration})")
    from backend.firstrun import notice_if_compiling

    notice_if_compiling("qball sim")
    sim, gains = load_sim(args)
    if args.controller:
        gains = apply_overrides(gains, {"controller": args.controller}, "--controller")
    path = resolve_mission_path(args.scenario)
    kind = read_yaml(path).get("kind", "waypoints")
    if kind == "idvd":
        try:
            from sim.planning import load_mission
            from sim.planning.fly import run_idvd_scenario
        except ImportError:
            raise UserError("IDVD missions need the planner (sim/planning), not installed in this build") from None
        check_zone(args, load_mission(path))
        metrics = run_idvd_scenario(path, args.out, seed=args.seed, sim=sim, gains=gains,
                                    follower=args.follower, figures=not args.no_figures)
    else:
        from sim.scenario import run_scenario
        mission = load_waypoint_mission(str(path))
        check_zone(args, mission)
        metrics = run_scenario(mission, args.out, seed=args.seed, sim=sim, gains=gains,
                               duration_s=args.duration, figures=not args.no_figures)
    summary = {k: metrics[k] for k in ("max_cross_track_error_m", "all_steps_settled", "realtime_factor",
                                       "tracking_rms_m") if k in metrics}
    print(json.dumps({"out": str(args.out), **summary}))
    return 0
