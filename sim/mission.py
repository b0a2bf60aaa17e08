"""Waypoint missions (`configs/missions/*.yaml` with `kind: waypoints`): typed, validated, loadable.

A mission lists waypoints in W (x North, y West, height above the floor, heading
in degrees, wait time) and how the operator flies it: when the throttle goes up,
whether to land at the end, how long to run.  `sim_overrides` and
`gains_overrides` patch the simulator or gains config for this mission (e.g. the
thesis' Optitrack height error in scenario 2), validated like the configs.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field, model_validator

from sim.config import CONFIG_DIR, ConfigError, SimConfig, _Strict, apply_overrides, read_yaml, validate
from sim.control.gains import GainsConfig
from sim.guidance.waypoints import Waypoint

MISSION_DIR = CONFIG_DIR / "missions"
MAX_WAYPOINTS = 1000         # the thesis' missions have under ten; each waypoint is a state-machine row per tick
MAX_COORD_M = 100.0          # no lab is larger; the station checks its own flyable zone on top of this
MAX_TIME_S = 3600.0
MAX_SWEEP_VALUES = 50
FLY_THROTTLE = 0.6           # the stick the operator holds after throttle-up (above the state machine's threshold)
Coord = Annotated[float, Field(ge=-MAX_COORD_M, le=MAX_COORD_M)]


class WaypointSpec(_Strict):
    x_m: float = Field(ge=-MAX_COORD_M, le=MAX_COORD_M)
    y_m: float = Field(ge=-MAX_COORD_M, le=MAX_COORD_M)
    height_m: float = Field(gt=0, le=MAX_COORD_M)
    heading_deg: float = Field(0.0, ge=-180, le=180)
    wait_s: float = Field(0.0, ge=0, le=MAX_TIME_S)

    def to_waypoint(self) -> Waypoint:
        return Waypoint(self.x_m, self.y_m, self.height_m, math.radians(self.heading_deg), self.wait_s)


class WaypointMission(_Strict):
    name: str
    kind: Literal["waypoints"] = "waypoints"
    description: str = ""
    waypoints: list[WaypointSpec] = Field(min_length=1, max_length=MAX_WAYPOINTS)
    throttle_up_s: float = Field(1.0, ge=0, le=MAX_TIME_S, description="when the operator raises the throttle stick")
    duration_s: float = Field(gt=0, le=3600)
    land_at_end: bool | None = Field(None, description="land once the last waypoint's wait is over; null: "
                                                        "`qball sim` hovers on, the station follows its settings")
    start_position_m: list[Coord] = Field(default_factory=lambda: [0.0, 0.0, 0.0], min_length=3, max_length=3)
    sweep: dict[str, Annotated[list[float], Field(max_length=MAX_SWEEP_VALUES)]] | None = Field(
        None, description="run once per value of one gains.limits field")
    sim_overrides: dict[str, Any] = Field(default_factory=dict)
    gains_overrides: dict[str, Any] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _sweep_one(self):
        if self.sweep is not None:
            if len(self.sweep) != 1:
                raise ValueError("sweep: give exactly one field to sweep")
            (key, values), = self.sweep.items()
            if key not in ("vlimit", "tlimit", "climit", "vlimith"):
                raise ValueError(f"sweep: '{key}' is not a gains.limits field")
            if not values:
                raise ValueError("sweep: no values")
        return self

    def waypoint_list(self) -> list[Waypoint]:
        return [w.to_waypoint() for w in self.waypoints]

    def throttle_phases(self, duration_s: float, dt: float) -> list[tuple[int, float]]:
        """How the operator flies it: (ticks, throttle stick) phases, down until throttle_up_s, then up."""
        n = int(round(duration_s / dt))
        n0 = min(int(round(self.throttle_up_s / dt)), n)
        return [(n0, 0.0), (n - n0, FLY_THROTTLE)]

    def ground_path(self) -> np.ndarray | None:
        """The commanded ground path (k, 2) in W, m: the waypoints where the vehicle moves horizontally
        (repeats dropped); None if it never does (a hover or a climb has no cross-track error)."""
        xy = np.array([[w.x_m, w.y_m] for w in self.waypoints])
        moves = np.linalg.norm(np.diff(xy, axis=0), axis=1) > 1e-6
        if not moves.any():
            return None
        return np.vstack([xy[0], xy[1:][moves]])


def resolve_mission_path(name_or_path: str) -> Path:
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml", ".json") and p.exists():
        return p
    cand = MISSION_DIR / f"{name_or_path}.yaml"
    if cand.exists():
        return cand
    known = sorted(q.stem for q in MISSION_DIR.glob("*.yaml"))
    raise ConfigError(f"unknown mission '{name_or_path}': not a file, and not one of {', '.join(known)}")


def load_waypoint_mission(name_or_path: str) -> WaypointMission:
    path = resolve_mission_path(name_or_path)
    data = read_yaml(path)
    kind = WaypointMission.model_fields["kind"].default    # the model declares its kind (sim/missions/waypoints.py)
    if isinstance(data, dict) and data.get("kind") not in (None, kind):     # no kind: the default kind, waypoints
        raise ConfigError(f"{path}: field 'kind': '{data.get('kind')}' is not a waypoint mission")
    return validate(WaypointMission, data, path)


def mission_configs(m: WaypointMission, sim: SimConfig, gains: GainsConfig) -> tuple[SimConfig, GainsConfig]:
    src = f"mission '{m.name}'"
    return apply_overrides(sim, m.sim_overrides, src + " sim_overrides"), apply_overrides(gains, m.gains_overrides, src + " gains_overrides")
