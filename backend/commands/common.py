"""Options every simulating subcommand shares: which vehicle, which simulator config, which gains."""
from __future__ import annotations

from pathlib import Path


def add_zone_option(p) -> None:
    p.add_argument("--settings", type=Path, default=None, metavar="FILE",
                   help="server settings YAML whose flyable_zone the mission must keep to "
                        "(default configs/server.yaml, the station's)")


def add_vehicle_options(p, vehicle_flag: str = "--vehicle", gains: bool = True) -> None:
    p.add_argument(vehicle_flag, dest="vehicle_file", type=Path, default=None, metavar="FILE",
                   help="vehicle file (airframe, rotors, sensors; e.g. configs/vehicle/crazyflie21.yaml); "
                        "default the Qball-X4")
    p.add_argument("--config", type=Path, default=None,
                   help="simulator config YAML (default configs/sim/default.yaml)")
    if gains:
        p.add_argument("--gains", type=Path, default=None,
                       help="gains YAML (default: the vehicle file's gains_file)")


def load_sim(args):
    """(SimConfig, GainsConfig) from --config, --vehicle and --gains."""
    from sim.config import load_sim_config
    from sim.control.gains import gains_for, load_gains

    sim = load_sim_config(getattr(args, "config", None), vehicle=getattr(args, "vehicle_file", None))
    gains_path = getattr(args, "gains", None)
    return sim, (load_gains(gains_path) if gains_path else gains_for(sim.vehicle))


def check_zone(args, mission, path=None, what: str = "mission") -> None:
    """UserError (one line) when the mission leaves the flyable zone: the station's check, before flying."""
    from backend.errors import UserError
    from backend.interlocks import mission_zone_errors, path_zone_errors
    from backend.settings import load_settings
    from sim.guidance.waypoints import load_fsm_config

    zone = load_settings(getattr(args, "settings", None)).flyable_zone
    fsm = load_fsm_config()
    errors = path_zone_errors(path, zone, fsm) if path is not None else mission_zone_errors(mission, zone, fsm)
    if errors:
        where = lambda loc: ".".join(str(p) for p in loc)  # noqa: E731
        raise UserError(f"{what} '{mission.name}' leaves the flyable zone: "
                        + "; ".join(f"{where(e['loc'])}: {e['msg']}" for e in errors[:5]))
