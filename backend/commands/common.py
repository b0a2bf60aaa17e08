"""Options every simulating subcommand shares: which vehicle, which simulator config, which gains."""
from __future__ import annotations

from pathlib import Path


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


def first_of(e: Exception) -> str:
    """An error of several lines (one per problem) as its first line and how many more: one line for the user."""
    lines = str(e).splitlines() or [type(e).__name__]
    return lines[0] + (f" (and {len(lines) - 1} more)" if len(lines) > 1 else "")
