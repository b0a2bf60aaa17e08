"""The IDVD mission kind (`kind: idvd`): the planner's optimised trajectory, flown as a reference.

The file format is sim/planning/problem.py `IdvdMission` (goals, obstacles, one
or more vehicles); the planner hook is sim/planning/mission.py `plan_mission`
(the station runs it in a worker process); each vehicle takes off to its start,
hovers `hover_before_s`, then follows its plan, re-planned in flight by the
update switch; `qball sim` flies it with sim/planning/fly.py
`run_idvd_scenario`.  No `.plan` mapping: a QGroundControl plan is a list of
points, the IDVD mission a goal the vehicle's own planner reaches.
"""
from __future__ import annotations

import math

from sim.missions.base import MissionKind, max_height_m, point_errors, zone_error

MAX_ZONE_ERRORS = 20


class IdvdKind(MissionKind):
    name = "idvd"
    title = "IDVD plan"
    order = 10
    flies = "reference"
    replans = True
    view = ("waypoints", "plan", "obstacles")
    no_plan = ("an IDVD mission is a goal the planner reaches (planned on the station), not a list of "
               "waypoints; export a waypoint mission")

    @property
    def model(self):
        from sim.planning.problem import IdvdMission   # ImportError in a build without the planner
        return IdvdMission

    def summary(self, doc: dict) -> str:
        return self.title

    def zone_errors(self, m, zone, fsm=None) -> list[dict]:
        hmax = max_height_m(zone, fsm)
        errors: list[dict] = []
        for i, v in enumerate(m.vehicles):
            for end in ("start", "goal"):
                x, y, h = getattr(v, end).position_m
                errors += point_errors(["vehicles", i, end, "position_m"], x, y, h, zone, hmax, "point")
        for i, o in enumerate(m.obstacles):
            # an obstacle wholly outside the zone cannot be in the way: a sign or unit slip, not a lab
            reach = getattr(o, "radius_m", None) or 0.5 * math.hypot(*o.size_m[:2])
            x, y = o.center_m[0], o.center_m[1]
            if not (zone.x_m[0] - reach <= x <= zone.x_m[1] + reach and zone.y_m[0] - reach <= y <= zone.y_m[1] + reach):
                errors.append(zone_error(["obstacles", i, "center_m"],
                                         f"({x}, {y}) m: the obstacle lies wholly outside the flyable zone "
                                         f"x {list(zone.x_m)}, y {list(zone.y_m)} m"))
        return errors[:MAX_ZONE_ERRORS]

    def plan(self, m, vehicle):
        from sim.planning import plan_mission
        return plan_mission(m, vehicle)

    def load(self, path):
        from sim.planning import load_mission
        return load_mission(path)

    def fly(self, m, path, out, *, seed, sim, gains, duration_s=None, follower="pid", figures=True) -> dict:
        from sim.planning.fly import run_idvd_scenario
        return run_idvd_scenario(path, out, seed=seed, sim=sim, gains=gains, follower=follower, figures=figures)


KIND = IdvdKind()
