"""Fly a planned IDVD mission in the simulator: take off, hover, follow the reference, re-plan, hover at the goal.

What `qball sim idvd_obstacle` (and any `kind: idvd` mission) runs.  The thesis'
architecture (Fig. 62): the planner's 200 Hz reference is interpolated at each
control tick and handed to the vehicle as guidance source 1, where the
follower chosen in the gains (`trajectory.follower`: the Cichella-style `pid`
follower over the inner loops, or the geometric `so3` controller) flies it;
the update switch compares the measured position with the reference every
`trajectory.replan.check_period_s` and re-plans from the current state
(position and velocity measured, acceleration and jerk from the reference, so
the commands stay continuous) when they differ by more than `threshold_m`.

Sequence per vehicle: the state machine takes off to the start point and
hovers there for the mission's `hover_before_s` (one waypoint with that wait);
when every vehicle is in continuous hover, all switch to guidance 1 on the
same tick, which is the manoeuvre's t = 0 (the planned references share that
clock, so the two-vehicle separation holds as planned).  After the reference
ends they hold its last sample (the goal, at rest) for HOVER_AFTER_S.

Outputs under `out`: recording.csv (the first vehicle; `recording_<name>.csv`
for the others), metrics.json, figures.  Frames: W (x North, y West, z Up), m, s.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sim.config import SimConfig, load_sim_config
from sim.control import memory as M
from sim.control.gains import GainsConfig, gains_for
from sim.flight import Flight
from sim.guidance.waypoints import Waypoint
from sim.guidance import waypoints as W
from sim.mission import FLY_THROTTLE
from sim.config import apply_overrides
from sim.recording import RecordingWriter, simulated_meta

from .idvd import Plan
from .mission import PlanResult, jsonable, plan_mission
from .obstacles import signed_distance
from .problem import load_mission
from .replan import needs_replan, replan

#: hover at the goal after the reference has ended, s
HOVER_AFTER_S = 5.0
#: the pre-manoeuvre phase (init, take-off, hover) must be done within hover_before_s + this, s
TAKEOFF_TIMEOUT_S = 60.0
#: pre-manoeuvre phase stepped in blocks of this many ticks (the manoeuvre starts at a block boundary)
PRE_BLOCK_TICKS = 10
#: arrival: the flown path enters this ball around the goal (m); its lag behind the reference's own
#: entry, added to the planned arrival time, is the flown arrival time (a rest-to-rest reference creeps
#: over its last centimetres: a plain radius test would date the arrival seconds early or late)
ARRIVAL_RADIUS_M = 0.05

#: no re-plan in the reference's last this many seconds: too little left to plan (the vehicle is nearly at rest)
REPLAN_END_GUARD_S = 0.5

@dataclass
class VehicleFlight:
    """One vehicle's flight: its simulator, the plan in force, what it was fed and what it logged."""

    name: str
    flight: Flight
    plan: Plan
    first_plan: Plan
    rows: list = field(default_factory=list)        # log blocks (n, NLOG)
    refs: list = field(default_factory=list)        # reference blocks (n, 10), aligned with the log rows
    tau: list = field(default_factory=list)         # manoeuvre time of each row, s (nan before it)
    replans: list = field(default_factory=list)     # dicts: t_s, discrepancy_m, feasible, solve_time_s, used
    last_replan_s: float = -math.inf
    aborted: str | None = None
    writer: RecordingWriter | None = None

    @property
    def col(self):
        """The column of a log row by name (this vehicle's own row, its rotors' included: sim.flight.LOG_ROW)."""
        return self.flight.log_layout

    @property
    def arrival_s(self) -> float:
        """Planned arrival of the plan in force, in manoeuvre time (s)."""
        return float(self.plan.t_offset_s + self.plan.reference.t[-1])

    def log(self, rows: np.ndarray, refs: np.ndarray, tau: np.ndarray) -> None:
        self.rows.append(rows)
        self.refs.append(refs)
        self.tau.append(tau)
        if self.writer:
            self.writer.write_rows(rows)


# ------------------------------------------------------------------------------------------- reference feed
def reference_rows(plan: Plan, tau: np.ndarray) -> np.ndarray:
    """The plan's reference at manoeuvre times tau (s): rows x, y, z, vx, vy, vz, ax, ay, az, yaw (W).

    Linear interpolation of the 200 Hz samples (the ticks fall on them unless a
    re-plan moved the clock); outside the plan the end samples are held, which
    at the goal is the vehicle at rest.
    """
    ref = plan.reference
    t = np.clip(np.asarray(tau, dtype=float) - plan.t_offset_s, ref.t[0], ref.t[-1])
    cols = [ref.position, ref.velocity, ref.acceleration, ref.attitude[:, 2:3]]
    data = np.concatenate(cols, axis=1)
    return np.stack([np.interp(t, ref.t, data[:, k]) for k in range(data.shape[1])], axis=-1)


def _measured_state(flight: Flight, ref_state: np.ndarray) -> np.ndarray:
    """What the update switch compares: Optitrack position and the onboard velocity estimate (W).

    Acceleration and jerk are the reference's: the new plan then starts with the
    commands the follower is applying, so attitude and thrust do not jump.
    """
    m = flight.m
    pos = np.array([m[M.M_POS_X], m[M.M_POS_Y], m[M.M_POS_Z]])
    vel = np.array([m[M.M_VX], m[M.M_VY], m[M.M_VZ_MC]])
    return np.stack([pos, vel, ref_state[2], ref_state[3]])


def _maybe_replan(v: VehicleFlight, tau: float, settings) -> None:
    """The update switch: re-plan from the measured state when it is off the reference by more than the threshold."""
    if not settings.enabled or len(v.replans) >= settings.max_replans:   # attempts, feasible or not
        return
    t_plan = tau - v.plan.t_offset_s
    if tau - v.last_replan_s < settings.min_interval_s or t_plan >= v.plan.reference.t[-1] - REPLAN_END_GUARD_S:
        return
    ref_state = v.plan.state_at(t_plan)
    meas = _measured_state(v.flight, ref_state)
    if not needs_replan(ref_state, meas, settings.threshold_m):
        return
    t0 = time.perf_counter()
    new = replan(v.plan, t_plan, meas)
    entry = dict(t_s=tau, discrepancy_m=float(np.linalg.norm(meas[0] - ref_state[0])), feasible=new.feasible,
                 solve_time_s=time.perf_counter() - t0, used=new.feasible)
    v.replans.append(entry)
    v.last_replan_s = tau
    if new.feasible:   # an infeasible re-plan is not flown: the old reference stays in force
        v.plan = new


# ------------------------------------------------------------------------------------------- flying
def _make_flight(plan: Plan, hover_before_s: float, sim: SimConfig, gains: GainsConfig, seed: int) -> Flight:
    start = plan.problem.start[0]
    heading = float(plan.problem.heading_rad)
    wp = Waypoint(float(start[0]), float(start[1]), float(start[2]), heading, hover_before_s)
    f = Flight(sim, gains, [wp], seed=seed, start_position=(float(start[0]), float(start[1]), 0.0),
               start_yaw_rad=heading)
    f.set_input("throttle", FLY_THROTTLE)
    return f


def fly_plans(plans: list[Plan], hover_before_s: float, sim: SimConfig, gains: GainsConfig, seed: int = 0,
              out: Path | None = None, meta: dict | None = None) -> tuple[list[VehicleFlight], float]:
    """Fly every vehicle's plan in lock-step (same clock); returns the flights and the manoeuvre start (s).

    Vehicle i runs with seed + i.  With `out`, the recordings are streamed there.
    """
    vehicles = []
    for i, p in enumerate(plans):
        f = _make_flight(p, hover_before_s, sim, gains, seed + i)
        v = VehicleFlight(p.problem.name, f, p, p)
        if out is not None:
            name = "recording.csv" if i == 0 else f"recording_{v.name}.csv"
            v.writer = RecordingWriter(out / name, f.columns, dict(meta or {}, vehicle_name=v.name, seed=seed + i))
        vehicles.append(v)
    try:
        t_start = _fly_all(vehicles, hover_before_s, gains)
    finally:
        for v in vehicles:
            if v.writer:
                v.writer.close()
    return vehicles, t_start


def fly_reference(problem, reference, sim: SimConfig, gains: GainsConfig, seed: int = 0,
                  hover_before_s: float = 0.0) -> VehicleFlight:
    """Fly any 200 Hz `Reference` (e.g. another planner's) for `problem`, without re-planning (no IDVD plan to
    re-plan from); returns the flight, for `vehicle_metrics`."""
    from .report import check

    as_plan = Plan(problem=problem, z=np.zeros(0), trajectory=None, reference=reference,
                   report=check(problem, reference))
    no_replan = apply_overrides(gains, {"trajectory": {"replan": {"enabled": False}}}, "fly_reference")
    vehicles, _ = fly_plans([as_plan], hover_before_s, sim, no_replan, seed)
    return vehicles[0]


def _fly_all(vehicles: list[VehicleFlight], hover_before_s: float, gains: GainsConfig) -> float:
    dt = vehicles[0].flight.dt
    # 1. take off and hover at the start, until every vehicle is in continuous hover (its wait is over)
    deadline = hover_before_s + TAKEOFF_TIMEOUT_S
    while not all(v.flight.state == W.ST_CONT_HOVER for v in vehicles):
        if vehicles[0].flight.t > deadline:
            states = {v.name: W.STATE_NAMES[v.flight.state] for v in vehicles}
            raise RuntimeError(f"take-off and hover not done after {deadline:.0f} s: {states}")
        for v in vehicles:
            rows = v.flight.run(PRE_BLOCK_TICKS * dt)
            v.log(rows, np.full((len(rows), 10), np.nan), np.full(len(rows), np.nan))
    t_start = vehicles[0].flight.t
    for v in vehicles:
        v.flight.set_input("guidance", 1)
    # 2. follow, in blocks of one discrepancy check each
    settings = gains.trajectory.replan
    block = max(1, int(round(settings.check_period_s / dt)))
    while True:
        active = [v for v in vehicles if v.aborted is None]
        if not active:
            break
        tau0 = active[0].flight.t - t_start
        if all(tau0 >= v.arrival_s + HOVER_AFTER_S for v in active):
            break
        for v in active:
            tau = v.flight.t - t_start + dt * np.arange(block)
            refs = reference_rows(v.plan, tau)
            rows = v.flight.run_reference(refs)
            v.log(rows, refs, tau)
            st = v.flight.state
            if st in (W.ST_LANDING, W.ST_LANDED, W.ST_ABORTED):
                v.aborted = W.LAND_REASONS[int(v.flight.fm[W.FM_LAND_REASON])] or W.STATE_NAMES[st]
                continue
            _maybe_replan(v, v.flight.t - t_start, settings)
    return t_start


# ------------------------------------------------------------------------------------------- metrics
def _stack(v: VehicleFlight) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.vstack(v.rows), np.vstack(v.refs), np.concatenate(v.tau)


def clearance(problem, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per sample: the gap between the vehicle's sphere and the nearest obstacle (m), and that gap minus the
    planner's clearance margin (the planner's 'clearance': >= 0 outside every safe zone)."""
    if not len(problem.obstacles):
        inf = np.full(len(pos), np.inf)
        return inf, inf
    sd = np.min([signed_distance(row, pos) for row in problem.obstacles], axis=0)
    gap = sd - problem.radius_m
    return gap, gap - problem.clearance_margin_m


def _first_inside_for_good(t: np.ndarray, dist: np.ndarray, radius: float) -> float:
    """First time after which dist stays below radius (nan if it never does)."""
    outside = np.flatnonzero(dist >= radius)
    if not outside.size:
        return float(t[0])
    k = outside[-1] + 1
    return float(t[k]) if k < len(t) else math.nan


def vehicle_metrics(v: VehicleFlight) -> dict:
    """One vehicle's flown metrics (m, s, deg; true positions from the simulator).

    tracking_*: |true - reference position| over the manoeuvre (0 .. planned
    arrival of the plan in force); min_clearance_m: smallest gap between the
    vehicle's sphere (the planner's radius) and an obstacle while airborne,
    min_safe_zone_margin_m the same minus the mission's clearance margin (the
    planner's 'clearance'); arrival_time_s: planned arrival plus the lag with
    which the vehicle, compared with the reference, enters ARRIVAL_RADIUS_M
    around the goal for good (nan if it never does); max_tilt_deg: true
    |roll|, |pitch| from the start of the manoeuvre on; replans: re-plans flown.
    """
    rows, refs, tau = _stack(v)
    C = v.col
    pb = v.first_plan.problem
    true = rows[:, [C["true_x"], C["true_y"], C["true_z"]]]
    t_f = v.arrival_s
    man = (tau >= 0) & (tau <= t_f)
    after = tau >= 0
    err = true[man] - refs[man, :3]
    e3 = np.linalg.norm(err, axis=1)
    gap, safe = clearance(pb, true)
    airborne = rows[:, C["fsm_state"]] > W.ST_INIT
    goal = pb.goal[0]
    d_true = np.linalg.norm(true[after] - goal, axis=1)
    d_ref = np.linalg.norm(refs[after, :3] - goal, axis=1)
    t_in_true = _first_inside_for_good(tau[after], d_true, ARRIVAL_RADIUS_M)
    t_in_ref = _first_inside_for_good(tau[after], d_ref, ARRIVAL_RADIUS_M)
    arrival = t_f + (t_in_true - t_in_ref)
    tilt = np.degrees(np.maximum(np.abs(rows[after, C["true_roll"]]), np.abs(rows[after, C["true_pitch"]])))
    att_err = np.degrees(np.hypot(rows[man, C["cmd_roll"]] - rows[man, C["true_roll"]],
                                  rows[man, C["cmd_pitch"]] - rows[man, C["true_pitch"]]))
    rep = v.first_plan.report
    return dict(
        vehicle=v.name,
        tracking_rms_m=float(np.sqrt(np.mean(e3 ** 2))),
        tracking_max_m=float(e3.max()),
        tracking_rms_horizontal_m=float(np.sqrt(np.mean(np.sum(err[:, :2] ** 2, axis=1)))),
        tracking_rms_vertical_m=float(np.sqrt(np.mean(err[:, 2] ** 2))),
        min_clearance_m=float(gap[airborne].min()),
        min_safe_zone_margin_m=float(safe[airborne].min()),
        planned_min_clearance_m=rep["min_gap_to_obstacle_m"],
        planned_min_safe_zone_margin_m=rep["min_clearance_m"],
        arrival_time_s=float(arrival),
        arrival_error_s=float(arrival - pb.desired_time_s),
        arrival_lag_s=float(t_in_true - t_in_ref),
        planned_arrival_time_s=t_f,
        desired_time_s=pb.desired_time_s,
        arrival_radius_m=ARRIVAL_RADIUS_M,
        final_position_error_m=float(np.linalg.norm(true[-1] - goal)),
        max_tilt_deg=float(tilt.max()),
        planned_max_tilt_deg=rep["max_tilt_deg"],
        attitude_tracking_rms_deg=float(np.sqrt(np.mean(att_err ** 2))),
        replans=sum(1 for r in v.replans if r["used"]),
        replan_attempts=v.replans,
        aborted=v.aborted,
    )


def _separation(vehicles: list[VehicleFlight]) -> float | None:
    if len(vehicles) < 2:
        return None
    pos = [np.vstack(v.rows)[:, [v.col["true_x"], v.col["true_y"], v.col["true_z"]]] for v in vehicles]
    n = min(len(p) for p in pos)
    return float(min(np.linalg.norm(a[:n] - b[:n], axis=1).min()
                     for i, a in enumerate(pos) for b in pos[i + 1:]))


def flight_metrics(result: PlanResult, vehicles: list[VehicleFlight], t_start: float, follower: str) -> dict:
    per = {v.name: vehicle_metrics(v) for v in vehicles}
    vals = list(per.values())
    out = dict(
        mission=result.mission.name,
        follower=follower,
        manoeuvre_start_s=t_start,
        # the whole mission's worst figures (one vehicle: its own)
        tracking_rms_m=max(m["tracking_rms_m"] for m in vals),
        tracking_max_m=max(m["tracking_max_m"] for m in vals),
        min_clearance_m=min(m["min_clearance_m"] for m in vals),
        min_safe_zone_margin_m=min(m["min_safe_zone_margin_m"] for m in vals),
        arrival_time_s=max(m["arrival_time_s"] for m in vals),
        arrival_error_s=max((m["arrival_error_s"] for m in vals), key=abs),
        desired_time_s=result.report["desired_time_s"],
        max_tilt_deg=max(m["max_tilt_deg"] for m in vals),
        replans=sum(m["replans"] for m in vals),
        aborted=next((m["aborted"] for m in vals if m["aborted"]), None),
        vehicles=per,
        planned=dict(feasible=result.feasible, solve_time_s=result.report["solve_time_s"],
                     min_clearance_m=result.report["min_clearance_m"], max_tilt_deg=result.report["max_tilt_deg"],
                     arrival_time_s=result.report["arrival_time_s"]),
    )
    sep = _separation(vehicles)
    if sep is not None:
        out["min_separation_m"] = sep
        out["required_separation_m"] = result.mission.min_separation_m
    return out


# ------------------------------------------------------------------------------------------- entry point
def run_idvd_scenario(path: str | Path, out: str | Path, seed: int = 0, sim: SimConfig | None = None,
                      gains: GainsConfig | None = None, follower: str | None = None, figures: bool = True) -> dict:
    """Plan the mission at `path` (a file or a mission name), fly it, write recording(s), metrics.json, figures.

    follower: "pid" or "so3" overrides the gains' trajectory.follower.  Returns the metrics.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sim = sim or load_sim_config()
    gains = gains or gains_for(sim.vehicle)
    if follower is not None:
        gains = apply_overrides(gains, {"trajectory": {"follower": follower}}, "--follower")
    mission = load_mission(path)
    result = plan_mission(mission, sim)
    if not result.feasible:
        raise RuntimeError(f"mission '{mission.name}' has no feasible plan: {result.report['infeasible_reason']}")
    meta = simulated_meta(mission.name, sim, gains, follower=gains.trajectory.follower)
    t0 = time.perf_counter()
    vehicles, t_start = fly_plans(result.plans, mission.hover_before_s, sim, gains, seed, out, meta)
    wall = time.perf_counter() - t0
    metrics = flight_metrics(result, vehicles, t_start, gains.trajectory.follower)
    duration = len(vehicles[0].rows) and float(np.vstack(vehicles[0].rows)[-1, vehicles[0].col["t"]])
    metrics.update(seed=seed, controller=gains.controller, duration_s=duration, wall_time_s=wall,
                   realtime_factor=duration * len(vehicles) / wall if wall > 0 else math.inf,
                   recordings={v.name: ("recording.csv" if i == 0 else f"recording_{v.name}.csv")
                               for i, v in enumerate(vehicles)})
    if figures:
        metrics["figures"] = [p.name for p in flown_figures(result, vehicles, t_start, out)]
    (out / "metrics.json").write_text(json.dumps(jsonable(metrics), indent=2))
    return metrics


# ------------------------------------------------------------------------------------------- figures
def flown_figures(result: PlanResult, vehicles: list[VehicleFlight], t_start: float, out: Path) -> list[Path]:
    """The thesis' chapter VIII plots: ground track with the obstacle and safe circle, position and height
    planned vs flown, attitude commanded vs actual, and a 3D view (PNG, matplotlib Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .figures import _COLORS, _draw_obstacles

    data = []
    for v in vehicles:
        rows, refs, tau = _stack(v)
        t = rows[:, v.col["t"]] - t_start
        data.append((v, rows, refs, t))
    files = []

    def save(fig, name):
        fig.tight_layout()
        fig.savefig(out / name, dpi=110)
        plt.close(fig)
        files.append(out / name)

    # ground track: planned (first plan), flown reference (with re-plans) and the true path
    fig, ax = plt.subplots(figsize=(7, 5))
    _draw_obstacles(ax, result)
    for i, (v, rows, refs, t) in enumerate(data):
        C = v.col
        c = _COLORS[i % len(_COLORS)]
        pl = v.first_plan.reference.position
        ax.plot(pl[:, 0], pl[:, 1], "--", color=c, lw=1.2, label=f"{v.name} planned")
        if v.replans:
            ok = t >= 0
            ax.plot(refs[ok, 0], refs[ok, 1], ":", color="k", lw=1, label=f"{v.name} reference with re-plans")
        ax.plot(rows[:, C["true_x"]], rows[:, C["true_y"]], color=c, lw=1.5, label=f"{v.name} flown")
    ax.plot([], [], ls="--", color="tab:red", label="safe zone")
    ax.set_aspect("equal")
    ax.set_xlabel("x (North), m")
    ax.set_ylabel("y (West), m")
    ax.set_title(f"{result.mission.name}: flown ground track")
    ax.legend(fontsize=7, loc="lower left")
    ax.grid(alpha=0.3)
    save(fig, "ground_track.png")

    # position vs time, planned vs flown, and the tracking error
    fig, axs = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
    for i, (v, rows, refs, t) in enumerate(data):
        C = v.col
        c = _COLORS[i % len(_COLORS)]
        for k, ax in enumerate(axs[:3]):
            ax.plot(t, refs[:, k], "k--", lw=1, label="reference" if i == 0 else None)
            ax.plot(t, rows[:, C[f"true_{'xyz'[k]}"]], color=c, lw=1.2, label=f"{v.name} flown")
        err = np.linalg.norm(rows[:, [C["true_x"], C["true_y"], C["true_z"]]] - refs[:, :3], axis=1)
        axs[3].plot(t, 100 * err, color=c, lw=1, label=v.name)
    for ax, lab in zip(axs, ("x (m)", "y (m)", "z (m)", "|error| (cm)")):
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axs[0].legend(fontsize=8)
    axs[-1].set_xlabel("time from the start of the manoeuvre (s)")
    save(fig, "position_time.png")

    # height: reference, sonar, true
    fig, ax = plt.subplots(figsize=(9, 4))
    for i, (v, rows, refs, t) in enumerate(data):
        C = v.col
        c = _COLORS[i % len(_COLORS)]
        ax.plot(t, rows[:, C["cmd_z_sigmoid"]], "k--", lw=1, label="height command" if i == 0 else None)
        ax.plot(t, rows[:, C["sonar"]], color=c, lw=0.6, alpha=0.5, label=f"{v.name} sonar")
        ax.plot(t, rows[:, C["true_z"]], color=c, lw=1.2, label=f"{v.name} true")
    ax.set_xlabel("time from the start of the manoeuvre (s)")
    ax.set_ylabel("height (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, "height.png")

    # attitude commanded vs actual (and the planned flatness attitude)
    fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for i, (v, rows, refs, t) in enumerate(data):
        C = v.col
        c = _COLORS[i % len(_COLORS)]
        pl = v.first_plan.reference
        for k, (ax, name) in enumerate(zip(axs, ("roll", "pitch"))):
            ax.plot(t, np.degrees(rows[:, C[f"cmd_{name}"]]), color="0.5", lw=0.8,
                    label=f"{v.name} commanded")
            ax.plot(t, np.degrees(rows[:, C[f"true_{name}"]]), color=c, lw=1.0, label=f"{v.name} actual")
            ax.plot(pl.t, np.degrees(pl.attitude[:, k]), "k--", lw=1, label="planned" if i == 0 else None)
            ax.set_ylabel(f"{name} (deg)")
            ax.grid(alpha=0.3)
    axs[0].legend(fontsize=8)
    axs[-1].set_xlabel("time from the start of the manoeuvre (s)")
    save(fig, "attitude.png")

    # 3D view
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    pb = result.plans[0].problem
    for row in pb.obstacles:
        if int(row[0]) in (0, 2):  # cylinders and spheres as vertical cylinders / spheres of their radius
            th = np.linspace(0, 2 * np.pi, 40)
            if int(row[0]) == 0:
                lo = row[5] if math.isfinite(row[5]) else pb.bounds[2, 0]
                hi = row[6] if math.isfinite(row[6]) else pb.bounds[2, 1]
                zz = np.array([lo, hi])
                X = row[1] + row[4] * np.cos(th)[None, :] * np.ones((2, 1))
                Y = row[2] + row[4] * np.sin(th)[None, :] * np.ones((2, 1))
                ax.plot_surface(X, Y, zz[:, None] * np.ones((1, 40)), color="0.5", alpha=0.4)
            else:
                u, w = np.meshgrid(th, np.linspace(0, np.pi, 20))
                ax.plot_surface(row[1] + row[4] * np.cos(u) * np.sin(w), row[2] + row[4] * np.sin(u) * np.sin(w),
                                row[3] + row[4] * np.cos(w), color="0.5", alpha=0.4)
    for i, (v, rows, refs, t) in enumerate(data):
        C = v.col
        c = _COLORS[i % len(_COLORS)]
        pl = v.first_plan.reference.position
        ax.plot(pl[:, 0], pl[:, 1], pl[:, 2], "--", color=c, lw=1)
        ax.plot(rows[:, C["true_x"]], rows[:, C["true_y"]], rows[:, C["true_z"]], color=c, lw=1.5, label=v.name)
    (x0, x1), (y0, y1), (z0, z1) = pb.bounds
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_zlim(z0, z1)
    ax.set_box_aspect((x1 - x0, y1 - y0, z1 - z0))   # true proportions: the lab box
    ax.set_xlabel("x (N), m")
    ax.set_ylabel("y (W), m")
    ax.set_zlabel("z (Up), m")
    ax.legend(fontsize=8)
    save(fig, "view_3d.png")
    return files
