"""The orbit mission kind (`kind: orbit`): circle a centre point at a radius and height.

The vehicle takes off to its start point on the circle (at `start_angle_deg`
from North towards West), hovers `hover_before_s`, then follows a closed-form
reference around the circle, `laps` times or for `duration_s`, counter-clockwise
(`ccw`, seen from above: North towards West) or clockwise, at `speed_m_s`.  The
speed ramps up from rest and back down over `ramp_s` (a smoothstep in speed:
tangential acceleration at most 1.5 speed / ramp_s), so the reference starts and
ends at rest on the circle, with continuous velocity and acceleration.

The reference is flown like an IDVD plan (guidance source 1, the trajectory
follower of the gains), without re-planning: there is nothing to re-plan, the
path is the circle.  Its attitude and thrust come from flatness (sim/planning/
flatness.py), so the station's check of the vehicle's limits is the planner's:
the tilt the circle needs (centripetal v^2 / r plus the ramp's tangential
acceleration) within the vehicle's `max_tilt_deg`, the thrust within its rotors'.

Everything about the kind is here: the file format (`OrbitMission`), the zone
check (the whole circle), arming (a planned reference), `qball sim`, the `.plan`
mapping (22 NAV_TAKEOFF, 18 NAV_LOITER_TURNS with the centre, the radius signed
by the direction, the turns; a duration rides in the `qball` key) and the
console's view (the circle, the plan path).  Frames: W (x North, y West, z Up);
m, s, rad.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Field, model_validator

from sim.config import _Strict
from sim.missions.base import MissionKind, max_height_m, zone_error

MAX_COORD_M = 100.0
MAX_TIME_S = 3600.0
MAX_LAPS = 100.0
MAX_SPEED_M_S = 5.0            # the gains' vlimit ceiling (sim/control/gains.py Limits)
CMD_NAV_LOITER_TURNS = 18      # MAVLink: params [turns, heading required, radius (m, > 0 clockwise), xtrack, yaw, x, y, z]
Coord = Annotated[float, Field(ge=-MAX_COORD_M, le=MAX_COORD_M)]


class OrbitMission(_Strict):
    """An orbit mission file: ``kind: orbit``."""

    name: str = Field(min_length=1)
    kind: Literal["orbit"]
    description: str = ""
    center_m: list[Coord] = Field(min_length=2, max_length=2, description="centre of the circle (x, y) in W, m")
    radius_m: float = Field(gt=0, le=MAX_COORD_M, description="radius of the circle, m")
    height_m: float = Field(gt=0, le=MAX_COORD_M, description="height of the circle above the floor, m")
    laps: float | None = Field(None, gt=0, le=MAX_LAPS, description="turns around the circle (or duration_s)")
    duration_s: float | None = Field(None, gt=0, le=MAX_TIME_S,
                                     description="time on the circle, ramps included (or laps)")
    direction: Literal["ccw", "cw"] = Field("ccw", description="ccw: North towards West seen from above")
    speed_m_s: float = Field(gt=0, le=MAX_SPEED_M_S, description="speed along the circle, m/s")
    ramp_s: float = Field(2.0, gt=0, le=60.0, description="time to reach the speed from rest, and to stop, s")
    start_angle_deg: float = Field(0.0, ge=-180, le=180,
                                   description="where on the circle it starts: from North towards West, deg")
    heading_deg: float = Field(0.0, ge=-180, le=180, description="constant heading during the orbit, deg")
    hover_before_s: float = Field(5.0, ge=0, le=MAX_TIME_S, description="hover at the start point first, s")
    sample_rate_hz: float = Field(200.0, gt=0, le=1000.0, description="rate of the reference (the loop's 200 Hz)")
    land_at_end: bool | None = Field(None, description="land once the orbit is flown; null: the station's settings")

    @model_validator(mode="after")
    def _extent(self):
        if (self.laps is None) == (self.duration_s is None):
            raise ValueError("give exactly one of laps and duration_s")
        if self.arc_m < self.speed_m_s * self.ramp_s - 1e-9:
            what = "laps" if self.laps is not None else "duration_s"
            raise ValueError(f"{what}: too short to reach {self.speed_m_s} m/s and stop again over ramp_s "
                             f"{self.ramp_s} s (the ramps alone take {self.speed_m_s * self.ramp_s:.3g} m of arc)")
        return self

    @property
    def arc_m(self) -> float:
        """Arc length flown, m: laps x 2 pi r, or what the duration covers (the ramps run at half speed)."""
        if self.laps is not None:
            return 2.0 * math.pi * self.radius_m * self.laps
        return self.speed_m_s * (self.duration_s - self.ramp_s)

    @property
    def orbit_s(self) -> float:
        """Time on the circle, s: the cruise plus the two ramps (each loses ramp_s / 2 against the cruise)."""
        return self.arc_m / self.speed_m_s + self.ramp_s

    @property
    def sign(self) -> float:
        return 1.0 if self.direction == "ccw" else -1.0

    def start_point(self) -> np.ndarray:
        a = math.radians(self.start_angle_deg)
        return np.array([self.center_m[0] + self.radius_m * math.cos(a),
                         self.center_m[1] + self.radius_m * math.sin(a), self.height_m])


def arc_profile(m: OrbitMission, t: np.ndarray) -> tuple[np.ndarray, ...]:
    """Arc length s, speed, tangential acceleration and jerk along the circle at times t (s), from rest to rest.

    Speed v(t) = V sigma(t / T_r) up, V, then V sigma((T - t) / T_r) down, sigma(u) = 3u^2 - 2u^3."""
    V, Tr, T = m.speed_m_s, m.ramp_s, m.orbit_s
    t = np.clip(np.asarray(t, float), 0.0, T)

    def ramp(u):        # integral, value, first and second derivative of sigma, in u
        u = np.clip(u, 0.0, 1.0)
        return u ** 3 - 0.5 * u ** 4, 3 * u ** 2 - 2 * u ** 3, 6 * u - 6 * u ** 2, 6 - 12 * u

    up, down = t < Tr, t > T - Tr
    s = np.empty_like(t)
    v = np.full_like(t, V)
    a = np.zeros_like(t)
    j = np.zeros_like(t)
    iu, su, du, ddu = ramp(t / Tr)
    s[:] = V * (t - 0.5 * Tr)                               # cruise
    s[up] = V * Tr * iu[up]
    v[up], a[up], j[up] = V * su[up], V * du[up] / Tr, V * ddu[up] / Tr ** 2
    idn, sdn, ddn, dddn = ramp((T - t) / Tr)
    s[down] = m.arc_m - V * Tr * idn[down]
    v[down], a[down], j[down] = V * sdn[down], -V * ddn[down] / Tr, V * dddn[down] / Tr ** 2
    return s, v, a, j


def orbit_reference(m: OrbitMission, gravity_m_s2: float, mass_kg: float):
    """The orbit's reference (sim/planning/trajectory.py `Reference`) sampled at the mission's rate, t from 0."""
    from sim.planning.flatness import attitude_thrust
    from sim.planning.trajectory import Reference

    n = int(math.ceil(m.orbit_s * m.sample_rate_hz)) + 1
    t = np.minimum(np.arange(n) / m.sample_rate_hz, m.orbit_s)
    s, v, at, jt = arc_profile(m, t)
    r, k = m.radius_m, m.sign
    th = math.radians(m.start_angle_deg) + k * s / r
    w1, w2, w3 = k * v / r, k * at / r, k * jt / r            # theta', theta'', theta'''
    c, sn = np.cos(th), np.sin(th)
    radial, tangent = np.stack([c, sn], -1), np.stack([-sn, c], -1)
    pos = np.column_stack([m.center_m[0] + r * c, m.center_m[1] + r * sn, np.full(n, m.height_m)])
    z = np.zeros((n, 1))
    vel = np.hstack([r * w1[:, None] * tangent, z])
    acc = np.hstack([r * w2[:, None] * tangent - r * (w1 ** 2)[:, None] * radial, z])
    jerk = np.hstack([r * (w3 - w1 ** 3)[:, None] * tangent - 3 * r * (w1 * w2)[:, None] * radial, z])
    psi = math.radians(m.heading_deg)
    phi, theta, thrust = attitude_thrust(acc, psi, gravity_m_s2, mass_kg)
    att = np.column_stack([phi, theta, np.full(n, psi)])
    return Reference(t, pos, vel, acc, jerk, att, thrust)


@dataclass(frozen=True)
class OrbitStart:
    """What arming reads of a plan's problem (sim/missions/base.py): name, start state (4, 3), heading."""

    name: str
    start: np.ndarray
    heading_rad: float


@dataclass
class OrbitPlan:
    problem: OrbitStart
    reference: object
    report: dict
    t_offset_s: float = 0.0

    @property
    def feasible(self) -> bool:
        return bool(self.report["feasible"])


@dataclass
class OrbitResult:
    """The orbit's planner answer, shaped as sim/planning/mission.py `PlanResult` (feasible, plans, report)."""

    mission: OrbitMission
    plans: list = field(default_factory=list)
    report: dict = field(default_factory=dict)

    @property
    def feasible(self) -> bool:
        return bool(self.report["feasible"])

    def references(self) -> dict:
        return {p.problem.name: p.reference for p in self.plans}

    def to_dict(self) -> dict:
        return dict(self.report)


def limits_report(m: OrbitMission, ref, vehicle) -> dict:
    """The reference against the vehicle's limits: tilt (max_tilt_deg) and thrust (its rotors' maximum)."""
    from sim.planning.flatness import tilt_from_vertical

    tilt = float(np.degrees(tilt_from_vertical(ref.attitude[:, 0], ref.attitude[:, 1]).max()))
    thrust = float(ref.thrust.max())
    tmax = float(vehicle.airframe.max_thrust_n)
    why = []
    if tilt > vehicle.max_tilt_deg:
        # centripetal v^2 / r and the ramp's 1.5 v / ramp_s: the speed that keeps the tilt within the limit
        g = vehicle.gravity_m_s2
        a_lim = g * math.tan(math.radians(vehicle.max_tilt_deg))
        v_max = math.sqrt(a_lim * m.radius_m)
        why.append(f"speed_m_s: {m.speed_m_s} m/s on a {m.radius_m} m circle needs {tilt:.1f} deg of tilt, more than "
                   f"the vehicle's {vehicle.max_tilt_deg:g} deg (at most {v_max:.2f} m/s at this radius)")
    if thrust > tmax:
        why.append(f"speed_m_s: the orbit needs {thrust:.2f} N of thrust, more than the rotors' {tmax:.2f} N")
    return {"feasible": not why, "infeasible_reason": "; ".join(why) or None, "max_tilt_deg": tilt,
            "max_thrust_n": thrust, "arrival_time_s": float(ref.t[-1]), "desired_time_s": None,
            "solve_time_s": 0.0, "min_clearance_m": None, "laps": m.arc_m / (2 * math.pi * m.radius_m),
            "lap_time_s": 2 * math.pi * m.radius_m / m.speed_m_s}


def plan_orbit(m: OrbitMission, vehicle) -> OrbitResult:
    ref = orbit_reference(m, vehicle.gravity_m_s2, vehicle.mass_kg)
    report = limits_report(m, ref, vehicle)
    start = np.zeros((4, 3))
    start[0] = m.start_point()
    plan = OrbitPlan(OrbitStart(m.name, start, math.radians(m.heading_deg)), ref, report)
    return OrbitResult(m, [plan], report)


# ------------------------------------------------------------------------------------------- flown
def orbit_metrics(m: OrbitMission, t: np.ndarray, pos: np.ndarray, t_start: float) -> dict:
    """How the flown positions (n, 3) at times t (s) kept the circle: radius and height errors on the cruise
    (between the ramps), and the lap time from the mean angular rate there."""
    T, Tr = m.orbit_s, m.ramp_s
    tau = t - t_start
    cruise = (tau >= Tr) & (tau <= T - Tr)
    d = pos[cruise, :2] - np.asarray(m.center_m)
    rad_err = np.hypot(d[:, 0], d[:, 1]) - m.radius_m
    h_err = pos[cruise, 2] - m.height_m
    ang = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    rate = np.polyfit(tau[cruise], ang, 1)[0] if cruise.sum() > 2 else float("nan")
    return {"radius_error_rms_m": float(np.sqrt(np.mean(rad_err ** 2))), "radius_error_max_m": float(np.abs(rad_err).max()),
            "radius_error_mean_m": float(rad_err.mean()),
            "height_error_rms_m": float(np.sqrt(np.mean(h_err ** 2))), "height_error_max_m": float(np.abs(h_err).max()),
            "angular_rate_rad_s": float(rate), "lap_time_s": float(2 * math.pi / abs(rate)),
            "lap_time_expected_s": 2 * math.pi * m.radius_m / m.speed_m_s,
            "direction_flown": "ccw" if rate > 0 else "cw", "cruise_s": float(max(T - 2 * Tr, 0.0))}


def fly_orbit(m: OrbitMission, out: Path, seed: int, sim, gains, figures: bool = False) -> dict:
    """Fly the orbit in the simulator (sim/planning/fly.py, without re-planning); recording.csv, metrics.json."""
    from sim.config import apply_overrides
    from sim.planning.fly import HOVER_AFTER_S, fly_plans
    from sim.recording import simulated_meta

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    result = plan_orbit(m, sim.vehicle)
    if not result.feasible:
        raise ValueError(f"orbit '{m.name}': {result.report['infeasible_reason']}")
    no_replan = apply_overrides(gains, {"trajectory": {"replan": {"enabled": False}}}, "orbit")
    meta = simulated_meta(m.name, sim, gains, follower=gains.trajectory.follower)
    t0 = time.perf_counter()
    vehicles, t_start = fly_plans(result.plans, m.hover_before_s, sim, no_replan, seed, out, meta)
    wall = time.perf_counter() - t0
    rows, C = np.vstack(vehicles[0].rows), vehicles[0].col
    t = rows[:, C["t"]]
    pos = rows[:, [C["true_x"], C["true_y"], C["true_z"]]]
    refs = np.vstack(vehicles[0].refs)
    on = np.isfinite(refs[:, 0]) & (t - t_start <= m.orbit_s)
    tracking = np.linalg.norm(pos[on] - refs[on, 0:3], axis=1)
    duration = float(t[-1])
    metrics = {"tracking_rms_m": float(np.sqrt(np.mean(tracking ** 2))), "tracking_max_m": float(tracking.max()),
               "mission": m.name, "kind": "orbit", "seed": seed, "controller": gains.controller,
               "follower": gains.trajectory.follower, "t_start_s": t_start, "orbit_s": m.orbit_s,
               "hover_after_s": HOVER_AFTER_S, "plan": result.to_dict(), **orbit_metrics(m, t, pos, t_start),
               "aborted": vehicles[0].aborted, "duration_s": duration, "wall_time_s": wall,
               "realtime_factor": duration / wall if wall > 0 else math.inf}
    if figures:
        metrics["figures"] = [_ground_track(m, rows, C, out / "ground_track.png").name]
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    return metrics


def _ground_track(m: OrbitMission, rows: np.ndarray, C, path: Path) -> Path:
    """C: the column of a log row by name (the vehicle's LOG_ROW layout)."""
    from sim.figures import ground_track

    a = np.linspace(0, 2 * math.pi, 73)
    circle = np.column_stack([m.center_m[0] + m.radius_m * np.cos(a), m.center_m[1] + m.radius_m * np.sin(a)])
    rec = {k: rows[:, C[k]] for k in ("t", "mocap_x", "mocap_y", "true_x", "true_y")}
    return ground_track(rec, path, circle.tolist(), f"Orbit {m.name}: ground track")


# ------------------------------------------------------------------------------------------- the kind
class OrbitKind(MissionKind):
    name = "orbit"
    title = "orbit"
    order = 20
    flies = "reference"
    view = ("circle", "plan")

    @property
    def model(self):
        return OrbitMission

    def summary(self, doc: dict) -> str:
        laps = doc.get("laps")
        extent = f"{laps:g} laps" if isinstance(laps, (int, float)) else f"{doc.get('duration_s', '?')} s"
        return f"orbit r {doc.get('radius_m', '?')} m, {extent}"

    def zone_errors(self, m: OrbitMission, zone, fsm=None) -> list[dict]:
        """The whole circle (centre +- radius) within the zone's x and y, its height within the allowed ones."""
        errors = []
        r = m.radius_m
        for k, (lo, hi) in enumerate((zone.x_m, zone.y_m)):
            c = m.center_m[k]
            if c - r < lo or c + r > hi:
                errors.append(zone_error(["center_m", k], f"the circle spans {'xy'[k]} {c - r:g}..{c + r:g} m "
                                                          f"(centre {c:g} +- radius {r:g} m), outside the flyable "
                                                          f"zone {'xy'[k]} {list((lo, hi))} m"))
        hmax = max_height_m(zone, fsm)
        if not zone.height_m[0] <= m.height_m <= hmax:
            errors.append(zone_error(["height_m"], f"{m.height_m} m is outside the allowed height "
                                                   f"{zone.height_m[0]}..{hmax} m"))
        if fsm is not None and abs(m.heading_deg) > fsm.heading_limit_deg:
            errors.append(zone_error(["heading_deg"], f"{m.heading_deg} deg exceeds the heading limit "
                                                      f"+-{fsm.heading_limit_deg} deg"))
        return errors

    def vehicle_errors(self, m: OrbitMission, vehicle) -> list[dict]:
        rep = plan_orbit(m, vehicle).report
        return [] if rep["feasible"] else [zone_error(["speed_m_s"], w.split(": ", 1)[1])
                                           for w in rep["infeasible_reason"].split("; ")]

    def plan(self, m, vehicle):
        return plan_orbit(m, vehicle)

    def fly(self, m, path, out, *, seed, sim, gains, duration_s=None, follower="pid", figures=True) -> dict:
        from sim.config import apply_overrides
        if follower:
            gains = apply_overrides(gains, {"trajectory": {"follower": follower}}, "--follower")
        return fly_orbit(m, out, seed, sim, gains, figures)

    # ---- QGroundControl .plan: take-off at the start point, one 18 NAV_LOITER_TURNS, the end
    def claims_plan(self, plan: dict) -> bool:
        items = (plan.get("mission") or {}).get("items") if isinstance(plan, dict) else None
        return isinstance(items, list) and any(isinstance(it, dict) and it.get("command") == CMD_NAV_LOITER_TURNS
                                               for it in items)

    def to_plan(self, doc: dict, frame: int) -> dict:
        from sim.missions import qgc_plan as Q

        m = OrbitMission.model_validate(doc)
        if frame not in Q.FRAMES:
            raise Q.PlanError(f"frame: {frame} is not a local frame (1 LOCAL_NED or 4 LOCAL_ENU)")
        sx, sy, _ = m.start_point()
        yaw = -m.heading_deg + 0.0
        items = [Q.plan_item(Q.CMD_NAV_TAKEOFF, frame, 1, [0, 0, 0, yaw, *Q.from_w(frame, sx, sy, m.height_m)],
                             m.height_m)]
        cx, cy, cz = Q.from_w(frame, m.center_m[0], m.center_m[1], m.height_m)
        # MAVLink's radius is positive clockwise seen from above; turns: the laps (a duration: its arc in turns)
        turns = m.arc_m / (2 * math.pi * m.radius_m)
        radius = m.radius_m if m.direction == "cw" else -m.radius_m
        items.append(Q.plan_item(CMD_NAV_LOITER_TURNS, frame, 2, [turns, 0, radius, None, cx, cy, cz], m.height_m))
        if m.land_at_end is not None:
            a = math.radians(m.start_angle_deg) + m.sign * m.arc_m / m.radius_m
            ex, ey = m.center_m[0] + m.radius_m * math.cos(a), m.center_m[1] + m.radius_m * math.sin(a)
            x, y, z = Q.from_w(frame, ex, ey, 0.0 if m.land_at_end else m.height_m)
            cmd = Q.CMD_NAV_LAND if m.land_at_end else Q.CMD_NAV_LOITER_UNLIM
            items.append(Q.plan_item(cmd, frame, 3, [0, 0, 0, None, x, y, z], 0.0 if m.land_at_end else m.height_m))
        extra = m.model_dump(mode="json", exclude_none=True,
                             exclude={"center_m", "radius_m", "height_m", "direction", "land_at_end"})
        return Q.plan_document(items, extra, cruise_speed_m_s=m.speed_m_s)

    def from_plan(self, plan, name, duration_s, origin):
        from sim.missions import qgc_plan as Q

        items = Q.plan_items(plan)
        notes, takeoff, orbit, end = [], None, None, None
        for i, it in enumerate(items):
            where = f"mission.items[{i}]"
            cmd = Q.simple_item(it, where).get("command")
            if Q.droppable(cmd):
                notes.append(Q.dropped_note(where, cmd))
                continue
            fr = Q.Frame(it.get("frame"), Q.check_origin(origin), where)
            params = Q.item_params(it, where)
            if cmd == Q.CMD_NAV_TAKEOFF and orbit is None and takeoff is None:
                takeoff = (Q.position(params, fr, where, need_z=False), params)
            elif cmd == CMD_NAV_LOITER_TURNS and orbit is None:
                orbit = (Q.position(params, fr, where), params, where)
            elif cmd in (Q.CMD_NAV_LAND, Q.CMD_NAV_LOITER_UNLIM) and orbit is not None and i == len(items) - 1:
                end = cmd == Q.CMD_NAV_LAND
            else:
                raise Q.PlanError(f"{where}.command: {Q.command_label(cmd)} does not map to an orbit (an orbit "
                                  "plan is 22 NAV_TAKEOFF, one 18 NAV_LOITER_TURNS, then 21 NAV_LAND or "
                                  "17 NAV_LOITER_UNLIM)")
        if orbit is None:
            raise Q.PlanError("mission.items: no 18 NAV_LOITER_TURNS (the orbit)")
        centre, params, where = orbit
        if centre is None:
            raise Q.PlanError(f"{where}.params[4:6]: no centre (an orbit needs x and y)")
        turns = Q.number(params[0], f"{where}.params[0] (turns)")
        radius = Q.number(params[2], f"{where}.params[2] (radius)")
        if radius == 0:
            raise Q.PlanError(f"{where}.params[2] (radius): 0 m, an orbit needs a radius")
        extra = plan.get("qball") if isinstance(plan.get("qball"), dict) else {}
        doc = {k: v for k, v in extra.items() if k in OrbitMission.model_fields}
        doc.update(name=name, kind="orbit", center_m=[centre[0], centre[1]], radius_m=abs(radius),
                   height_m=centre[2], direction="cw" if radius > 0 else "ccw", land_at_end=end)
        if "duration_s" not in doc:
            doc.setdefault("laps", turns)
        if duration_s is not None:
            doc.pop("laps", None)
            doc["duration_s"] = duration_s
        if "speed_m_s" not in doc:
            speed = (plan.get("mission") or {}).get("cruiseSpeed")
            if not isinstance(speed, (int, float)) or not speed > 0:
                raise Q.PlanError("mission.cruiseSpeed: an orbit needs its speed (m/s)")
            doc["speed_m_s"] = float(speed)
        if takeoff is not None and takeoff[0] is not None:
            x, y, _ = takeoff[0]
            doc.setdefault("start_angle_deg", math.degrees(math.atan2(y - centre[1], x - centre[0])))
        return doc, notes

    def shapes(self, doc: dict) -> dict:
        try:
            m = OrbitMission.model_validate(doc)
        except ValueError:
            return {}
        return {"circle": {"center_m": list(m.center_m), "radius_m": m.radius_m, "height_m": m.height_m,
                           "direction": m.direction}}


KIND = OrbitKind()
