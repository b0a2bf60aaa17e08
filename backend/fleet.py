"""Several vehicles in one station: the coordinated arming of a multi-vehicle IDVD mission and the
separation between the vehicles (live and the minimum since their flights began).

Each vehicle keeps its own session (state machine, loop thread, telemetry, recording, controls); this
module only couples them where the mission does: one plan for all of them, one start time for their
plans (`sim.planning.feed.StartTogether`), and the distance between them watched from outside every loop.
"""
from __future__ import annotations

import itertools
import math
import threading
import time

import numpy as np
from fastapi import HTTPException

from sim.guidance.waypoints import ST_ABORTED, ST_INIT, ST_LANDED, Waypoint

IDLE_STATES = (ST_INIT, ST_LANDED, ST_ABORTED)
POSITION_FIELDS = (("mocap_x", "mocap_y", "mocap_z"), ("true_x", "true_y", "true_z"))   # measured first
PLAN_SUMMARY = ("feasible", "solve_time_s", "min_clearance_m", "max_tilt_deg", "arrival_time_s", "desired_time_s")


def is_idle(session) -> bool:
    snap = session.snapshot()
    return int(snap["fsm_state"]) in IDLE_STATES if snap and snap.get("fsm_state") is not None else True


def position_of(snap: dict | None):
    """The vehicle's position in W (m) as the station knows it: motion capture, else the simulator's truth."""
    if not snap:
        return None
    for keys in POSITION_FIELDS:
        p = [snap.get(k) for k in keys]
        if all(v is not None for v in p):
            return np.array(p, float)
    return None


def arm_planned(m, state) -> dict:
    """Plan a mission of a planned kind (sim/missions/: IDVD, ...) and arm it: each vehicle takes off to its
    start, hovers `hover_before_s`, then follows its plan (re-planned in flight only if the kind `replans`).

    A mission of N vehicles on a station of at least N arms the station's first N vehicles with the
    mission's N plans in order, whichever vehicle the request named; their plans start together once all
    of them hover at their starts.  A station of fewer vehicles flies the mission's first plan on the
    named vehicle.
    """
    from backend import workers, interlocks
    from sim.missions import kind_of
    from sim.planning.feed import ReferenceFeeder, StartTogether

    kind = kind_of(m)

    # planned in a worker process (backend/workers.py): this request's thread only waits
    result = workers.submit(state.settings, workers.plan_job, m, state.sim.vehicle).result()
    report = result.to_dict()
    if not result.feasible:
        raise HTTPException(422, [{"loc": ["mission"], "msg": f"the plan is infeasible: {report.get('infeasible_reason')}",
                                   "type": "value_error"}])
    for plan in result.plans:
        outside = interlocks.path_zone_errors(plan.reference.position, state.settings.flyable_zone, state.fsm)
        if outside:
            raise HTTPException(422, outside)
    names = list(state.sessions)
    if len(result.plans) > 1 and len(names) >= len(result.plans):
        pairs = list(zip(result.plans, names))
    else:
        pairs = [(result.plans[0], state.vehicle_name)]
    busy = [n for _, n in pairs if not is_idle(state.sessions[n])]
    if busy:
        raise HTTPException(409, f"{', '.join(busy)} {'is' if len(busy) == 1 else 'are'} flying: land or abort first")
    together = StartTogether(len(pairs)) if len(pairs) > 1 else None
    armed = {}
    for plan, name in pairs:
        s = state.sessions[name]
        start = plan.problem.start[0]
        yaw = float(plan.problem.heading_rad)
        wp = [Waypoint(float(start[0]), float(start[1]), float(start[2]), yaw, float(m.hover_before_s))]
        replan = s.gains.trajectory.replan
        if not kind.replans:
            replan = replan.model_copy(update={"enabled": False})
        # the re-planner runs beside the loop: this process's, or the loop process's own (backend/loopproc.py)
        feeder = ReferenceFeeder(plan, replan, together, workers.replanner(state.settings) if s.loop_here else None)
        rec = s.arm(m.name, wp, feeder=feeder, start_position=(float(start[0]), float(start[1]), 0.0),
                    start_yaw_rad=yaw, land_at_end=interlocks.land_at_end(m, state.settings.interlocks))
        armed[name] = {"plan": plan.problem.name, "recording": rec}
    if state.separation is not None:
        state.separation.mission = {"mission": m.name, "vehicles": list(armed),
                           "min_separation_m": m.min_separation_m if len(armed) > 1 else None}
    out = {"armed": m.name, "recording": armed.get(state.vehicle_name, next(iter(armed.values())))["recording"],
           "plan": {k: report.get(k) for k in PLAN_SUMMARY}}
    if len(state.sessions) > 1:
        out["vehicles"] = armed
    return out


class SeparationMonitor:
    """Distances between every pair of vehicles, sampled at `rate_hz` on its own thread from the sessions'
    snapshots (never from a loop), with the minimum since the pair's current flights began."""

    def __init__(self, sessions: dict, radii_m: dict[str, float], rate_hz: float):
        self.sessions = sessions
        self.radii_m = radii_m
        self.period = 1.0 / rate_hz
        self.mission: dict | None = None      # the armed multi-vehicle mission: its separation rule
        self._last: dict[str, np.ndarray] = {}
        self._flights: dict[str, str | None] = {}
        self._pairs = {pair: {"now_m": None, "min_m": None, "min_t_s": None}
                       for pair in itertools.combinations(sessions, 2)}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="separation", daemon=True)

    def start(self) -> "SeparationMonitor":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2)

    def sample(self) -> None:
        snaps = {n: s.snapshot() for n, s in self.sessions.items()}
        with self._lock:
            started = set()
            for n, snap in snaps.items():
                rec = (snap or {}).get("recording")
                if rec is not None and rec != self._flights.get(n):
                    started.add(n)          # a new flight: its pairs' minimum starts again
                self._flights[n] = rec
                p = position_of(snap)
                if p is not None:
                    self._last[n] = p         # a lost motion-capture sample holds the last position
            for (a, b), v in self._pairs.items():
                if a in started or b in started:
                    v["min_m"] = v["min_t_s"] = None
                if a in self._last and b in self._last:
                    d = float(np.linalg.norm(self._last[a] - self._last[b]))
                    v["now_m"] = d
                    if v["min_m"] is None or d < v["min_m"]:
                        v["min_m"], v["min_t_s"] = d, (snaps[a] or {}).get("t")

    def report(self) -> list[dict]:
        with self._lock:
            return [{"a": a, "b": b, "now_m": _r(v["now_m"]), "min_m": _r(v["min_m"]), "min_at_t_s": _r(v["min_t_s"]),
                     "contact_m": self.radii_m[a] + self.radii_m[b]} for (a, b), v in self._pairs.items()]

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            self.sample()
            next_t += self.period
            self._stop.wait(max(0.0, next_t - time.monotonic()))


def _r(v):
    return None if v is None or not math.isfinite(v) else round(float(v), 4)
