"""The waypoint mission kind (`kind: waypoints`, the default): the state machine flies a list of waypoints.

The file format is sim/mission.py `WaypointMission` (the thesis' scenarios 1-4,
`hover`); the state machine (sim/guidance/waypoints.py) flies the list from the
start position with the mission's sim/gains overrides; `qball sim` flies it
with sim/scenario.py `run_scenario`; the `.plan` mapping is
sim/missions/qgc_plan.py's waypoint list (take-off, waypoints, holds, the end).
"""
from __future__ import annotations

from sim.missions.base import MissionKind, max_height_m, point_errors, zone_error

MAX_ZONE_ERRORS = 20        # enough to fix; a huge bad mission must not make a huge answer


class WaypointsKind(MissionKind):
    name = "waypoints"
    title = "waypoints"
    order = 0
    default = True
    flies = "waypoints"
    view = ("waypoints",)

    @property
    def model(self):
        from sim.mission import WaypointMission
        return WaypointMission

    def summary(self, doc: dict) -> str:
        wps = doc.get("waypoints", [])
        n = len(wps) if isinstance(wps, list) else 0
        return f"{n} waypoint" + ("" if n == 1 else "s")

    def zone_errors(self, m, zone, fsm=None) -> list[dict]:
        hmax = max_height_m(zone, fsm)
        errors: list[dict] = []
        for i, w in enumerate(m.waypoints):
            errors += point_errors(["waypoints", i], w.x_m, w.y_m, w.height_m, zone, hmax, "waypoint")
            if fsm is not None and abs(w.heading_deg) > fsm.heading_limit_deg:
                errors.append(zone_error(["waypoints", i, "heading_deg"],
                                         f"{w.heading_deg} deg exceeds the heading limit +-{fsm.heading_limit_deg} deg"))
            if len(errors) >= MAX_ZONE_ERRORS:
                return errors
        sx, sy, sz = m.start_position_m
        for k, v, (lo, hi) in ((0, sx, zone.x_m), (1, sy, zone.y_m)):
            if not lo <= v <= hi:
                errors.append(zone_error(["start_position_m", k], f"{v} m is outside the flyable zone "
                                                                  f"{'xy'[k]} {[lo, hi]} m: the vehicle starts there"))
        if not 0.0 <= sz <= zone.height_m[1]:
            errors.append(zone_error(["start_position_m", 2],
                                     f"{sz} m: the start height must lie in 0..{zone.height_m[1]} m"))
        return errors

    def station_errors(self, m) -> list[dict]:
        if m.sweep is not None:
            return [zone_error(["sweep"], "a sweep flies once per value with `qball sim`; the station flies one "
                                          "flight per arm: upload one mission per value")]
        return []

    def overrides(self, m) -> tuple[dict, dict]:
        return m.sim_overrides, m.gains_overrides

    def start_position(self, m) -> tuple[float, float, float]:
        sx, sy, sz = m.start_position_m
        return sx, sy, sz

    def waypoints(self, m) -> list:
        return m.waypoint_list()

    def load(self, path):
        from sim.mission import load_waypoint_mission
        return load_waypoint_mission(str(path))

    def fly(self, m, path, out, *, seed, sim, gains, duration_s=None, follower="pid", figures=True) -> dict:
        from sim.scenario import run_scenario
        return run_scenario(m, out, seed=seed, sim=sim, gains=gains, duration_s=duration_s, figures=figures)

    def to_plan(self, doc: dict, frame: int) -> dict:
        from sim.missions.qgc_plan import waypoints_to_plan
        return waypoints_to_plan(doc, frame)

    def from_plan(self, plan, name, duration_s, origin):
        from sim.missions.qgc_plan import waypoints_from_plan
        return waypoints_from_plan(plan, name, duration_s, origin)


KIND = WaypointsKind()
