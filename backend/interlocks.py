"""The station's interlocks: what it refuses, and what it does on its own, to keep a real vehicle safe.

One service for every entry point (REST routes, `qball sim`, `qball plan`, the
server's loop); the routers only call it.

- Flyable zone: one check for every mission kind, declared by the kind
  (sim/missions/: waypoints and hover, an IDVD mission's starts, goals and
  obstacles, ...), and a planned path.
- Gains: a change must pass the command-unit rules (backend/gainrules.py) and
  leave every linearized loop of the flight software stable with the margins of
  the server settings (sim/control/stability.py); the controller structure
  (`controller`, `trajectory.follower`) changes only on the ground.
- Guidance: the trajectory source is refused while no reference is being fed
  (with zeros as the reference the vehicle flies to the floor).
- In flight (`FlightMonitor`, on the loop thread between ticks): low battery
  warns, then lands; a finished IDVD flight lands (waypoint missions land
  through the state machine's own land_at_end).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import yaml
from fastapi import HTTPException

from backend.settings import Interlocks, Zone
from sim.config import CONFIG_DIR
from sim.control.gains import GainsConfig
from sim.guidance import waypoints as W
from sim.missions.base import max_height_m

AIRBORNE = (W.ST_TAKEOFF, W.ST_GOTO, W.ST_HOVER, W.ST_CONT_HOVER, W.ST_LANDING)
ON_GROUND = (W.ST_INIT, W.ST_LANDED, W.ST_ABORTED)
MAX_ZONE_ERRORS = 20        # enough to fix; a huge bad mission must not make a huge answer


def _err(loc, msg: str) -> dict:
    return {"loc": list(loc), "msg": msg, "type": "value_error"}


# ---------------------------------------------------------------- flyable zone
def mission_zone_errors(m, zone: Zone, fsm=None) -> list[dict]:
    """Every place a mission would send the vehicle outside the flyable zone, as its kind checks it
    (sim/missions/<kind>.py `zone_errors`)."""
    from sim.missions import kind_of
    return kind_of(m).zone_errors(m, zone, fsm)[:MAX_ZONE_ERRORS]


def path_zone_errors(position: np.ndarray, zone: Zone, fsm=None, loc=("plan",)) -> list[dict]:
    """A planned path (n, 3) in W, m: where it first leaves the flyable zone, if it does."""
    p = np.asarray(position, float).reshape(-1, 3)
    lo = np.array([zone.x_m[0], zone.y_m[0], zone.height_m[0]])
    hi = np.array([zone.x_m[1], zone.y_m[1], max_height_m(zone, fsm)])
    out = (p < lo - 1e-9) | (p > hi + 1e-9)
    if not out.any():
        return []
    i, k = np.argwhere(out)[0]
    return [_err(list(loc), f"the planned path leaves the flyable zone: {'xyz'[k]} = {p[i, k]:.3f} m at sample {i} "
                            f"of {len(p)} (zone {'xyz'[k]} {lo[k]:g}..{hi[k]:g} m); narrow the mission's bounds")]


# ---------------------------------------------------------------- gains
def _leaves(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        path = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            out.update(_leaves(v, path))
        else:
            out[path] = v
    return out


def _value(v) -> str:
    return f"{v:g}" if isinstance(v, (int, float)) and not isinstance(v, bool) else str(v)


def stability_errors(new: GainsConfig, vehicle, rules: Interlocks, old: GainsConfig | None = None) -> list[dict]:
    """Errors of the loops these gains would fly with: unstable, or below the margins of the settings."""
    from sim.control.stability import flight_loops, margins

    vals = _leaves(new.model_dump())
    changed = {k for k, v in _leaves(old.model_dump()).items() if vals.get(k) != v} if old is not None else set()
    errors = []
    for loop in flight_loops(new, vehicle):
        m = margins(loop)
        named = [f for f in loop.fields if f in changed] or list(loop.fields[:3])
        with_ = ", ".join(f"{f.rsplit('.', 1)[-1]} = {_value(vals[f])}" for f in named)
        loc = named[0].split(".") if named else []
        if not m.stable:
            errors.append(_err(loc, f"{loop.name} unstable with {with_}: a closed-loop pole at "
                                    f"{m.max_real_pole:+.3g} 1/s"))
        elif m.phase_margin_deg < rules.phase_margin_min_deg:
            errors.append(_err(loc, f"{loop.name} too close to instability with {with_}: phase margin "
                                    f"{m.phase_margin_deg:.1f} deg, at least {rules.phase_margin_min_deg:g} deg"))
        elif m.gain_margin_db < rules.gain_margin_min_db:
            errors.append(_err(loc, f"{loop.name} too close to instability with {with_}: gain margin "
                                    f"{m.gain_margin_db:.2f} dB, at least {rules.gain_margin_min_db:g} dB"))
    return errors


def accepts(new: GainsConfig, vehicle, rules: Interlocks, field: str) -> bool:
    """Whether a change of `field` to these gains passes the checks a PATCH meets: the command-unit rules
    and, of the loops the field is in, stability and the margins (the loops it is not in are as they were)."""
    from backend.gainrules import command_unit_errors
    from sim.control.stability import flight_loops, margins

    if command_unit_errors(new, vehicle):
        return False
    for loop in flight_loops(new, vehicle):
        if field in loop.fields:
            m = margins(loop)
            if not (m.stable and m.phase_margin_deg >= rules.phase_margin_min_deg
                    and m.gain_margin_db >= rules.gain_margin_min_db):
                return False
    return True


def loop_fields(gains: GainsConfig, vehicle) -> set[str]:
    """The gain fields some linearized flight loop depends on (sim/control/stability.py)."""
    from sim.control.stability import flight_loops
    return {f for loop in flight_loops(gains, vehicle) for f in loop.fields}


def gain_errors(new: GainsConfig, vehicle, rules: Interlocks, old: GainsConfig | None = None) -> list[dict]:
    """The command-unit rules, then (if they pass) the linearized loops' stability and margins."""
    from backend.gainrules import command_unit_errors

    return command_unit_errors(new, vehicle) or stability_errors(new, vehicle, rules, old)


def flight_state(session) -> int:
    snap = session.snapshot()
    return int(snap["fsm_state"]) if snap and snap.get("fsm_state") is not None else W.ST_INIT


def check_structure_change(new: GainsConfig, old: GainsConfig, session) -> None:
    """409 when the controller or the follower would change while the vehicle is off the ground."""
    for name, a, b in (("controller", old.controller, new.controller),
                       ("trajectory.follower", old.trajectory.follower, new.trajectory.follower)):
        if a != b and flight_state(session) not in ON_GROUND:
            raise HTTPException(409, f"{name} changes only on the ground ({a} -> {b} refused in flight): "
                                     "land first")


# ---------------------------------------------------------------- guidance
def check_guidance(source: int, session) -> None:
    """409 for the trajectory source while no trajectory reference is being fed."""
    if source != 1:
        return
    feeder = session.feeder
    if feeder is None:
        raise HTTPException(409, "no trajectory to follow: arm an IDVD mission (it switches the guidance itself "
                                 "once hovering at its start)")
    if feeder.tau is None:
        raise HTTPException(409, "the trajectory has not started: the IDVD mission switches to it once the "
                                 "vehicle hovers at its start")


# ---------------------------------------------------------------- battery and mission end, in flight
def battery_levels(battery) -> dict:
    """The console's and the monitor's battery thresholds (V) from the vehicle's battery file and health.yaml."""
    h = yaml.safe_load((CONFIG_DIR / "console" / "health.yaml").read_text())["battery"]
    span = battery.v_full_v - battery.v_empty_v
    return {"full_v": battery.v_full_v, "empty_v": battery.v_empty_v,
            "warn_v": round(battery.v_empty_v + h["warn_fraction"] * span, 3),
            "critical_v": round(battery.v_empty_v + h["critical_fraction"] * span, 3),
            "critical_hold_s": float(h["critical_hold_s"])}


@dataclass
class FlightMonitor:
    """Runs on the loop thread after every tick (VehicleSession.monitors): battery, take-off time and mission end.

    It acts through the vehicle's own inputs (land), as the operator would, so the
    state machine records the landing and its reason as usual.
    """

    levels: dict
    rules: Interlocks
    dt: float
    battery: str = "ok"              # ok | low | critical
    action: str | None = None        # what the station did on its own, in words
    _below_s: float = 0.0
    _takeoff_s: float = 0.0
    _landed_for: str | None = None

    def on_arm(self) -> None:
        self.action, self._below_s, self._takeoff_s, self._landed_for, self.battery = None, 0.0, 0.0, None, "ok"

    def __call__(self, session, row: np.ndarray) -> None:
        st = int(row[session.col["fsm_state"]])
        v = float(row[session.col["battery_v"]])
        if math.isfinite(v):
            self.battery = "critical" if v < self.levels["critical_v"] else "low" if v < self.levels["warn_v"] else "ok"
            self._below_s = self._below_s + self.dt if self.battery == "critical" else 0.0
        self._takeoff_s = self._takeoff_s + self.dt if st == W.ST_TAKEOFF else 0.0
        if st not in AIRBORNE or st == W.ST_LANDING:
            return
        if self.rules.low_battery_land and self._below_s >= self.levels["critical_hold_s"]:
            self._land(session, f"battery {v:.2f} V below {self.levels['critical_v']:g} V for "
                                f"{self.levels['critical_hold_s']:g} s: landing")
            return
        limit = self.rules.takeoff_timeout_s
        if limit is not None and self._takeoff_s >= limit:
            c = session.col
            self._land(session, f"take-off: {float(row[c['mocap_z']]):.2f} m of {float(row[c['cmd_z']]):.2f} m "
                                f"after {limit:g} s: landing")
            self._takeoff_s = 0.0
            return
        feeder = session.feeder
        if feeder is not None and session.land_at_end and feeder.tau is not None:
            end = float(feeder.plan.reference.t[-1]) + float(getattr(feeder.plan, "t_offset_s", 0.0))
            if feeder.tau >= end + self.rules.mission_end_hover_s:
                self._end_mission(session)

    def _land(self, session, why: str) -> None:
        session.vehicle.set_input("land", 1)
        self.action = why

    def _end_mission(self, session) -> None:
        """Back to the state machine with its land-at-end set: it lands where the vehicle is, reason mission_end."""
        session.vehicle.set_land_at_end(True)
        session.vehicle.set_input("guidance", 0)
        self.action = "the planned trajectory is flown: landing at its goal"

    def telemetry(self) -> dict:
        return {"battery_level": self.battery, "interlock": self.action}


def install(state) -> list[FlightMonitor]:
    """A flight monitor on each of this server's vehicle sessions (called once when the state is built)."""
    out = []
    for name, session in state.sessions.items():
        if not session.loop_here:
            continue           # its loop runs in the loop process, which installs its monitor (backend/loopproc.py)
        mon = FlightMonitor(battery_levels(state.sims[name].battery), state.settings.interlocks, session.dt)
        session.monitors.append(mon)
        out.append(mon)
    return out


def land_at_end(mission, rules: Interlocks) -> bool:
    own = getattr(mission, "land_at_end", None)
    return rules.land_at_mission_end if own is None else bool(own)
