"""The mission-kind registry (sim/missions/): the kinds found by import, and a kind defined only here.

A kind registered at run time is listed (`GET /api/mission-kinds`, the missions list with its label),
validated on upload with its own model and zone check, armed by the generic arm (the state machine flies
its waypoints), and refused for a .plan with its own reason: no station code names it.
"""
from __future__ import annotations

from typing import Literal

import pytest
from pydantic import Field

from server_fixtures import auth, client_for, control, make_state
from sim import missions as M
from sim.config import _Strict
from sim.guidance.waypoints import Waypoint
from sim.missions.base import MissionKind, max_height_m, point_errors


class PointMission(_Strict):
    name: str
    kind: Literal["point"]
    x_m: float
    y_m: float
    height_m: float = Field(gt=0)
    wait_s: float = Field(5.0, ge=0)


class PointKind(MissionKind):
    name = "point"
    title = "a point"
    order = 99
    flies = "waypoints"
    view = ("waypoints",)
    no_plan = "a test kind"

    @property
    def model(self):
        return PointMission

    def summary(self, doc):
        return f"hold at ({doc.get('x_m')}, {doc.get('y_m')})"

    def zone_errors(self, m, zone, fsm=None):
        return point_errors([], m.x_m, m.y_m, m.height_m, zone, max_height_m(zone, fsm), "waypoint")

    def waypoints(self, m):
        return [Waypoint(m.x_m, m.y_m, m.height_m, 0.0, m.wait_s)]

    def start_position(self, m):
        return m.x_m, m.y_m, 0.0


def test_the_shipped_kinds_are_found_by_import():
    assert M.names()[:2] == ["waypoints", "idvd"]
    assert M.default_kind().name == "waypoints" and sum(k.default for k in M.REGISTRY.values()) == 1
    assert M.kind_of({"name": "x"}).name == "waypoints"              # no kind: the default one
    for name, k in M.REGISTRY.items():
        assert k.name == name and k.flies in ("waypoints", "reference")
        assert set(k.view) <= {"waypoints", "plan", "obstacles", "circle"}
        assert (k.no_plan is None) or isinstance(k.no_plan, str)
    with pytest.raises(M.UnknownKind, match="is not one of: waypoints, idvd"):
        M.kind_named("spiral")


@pytest.fixture()
def point_kind():
    kind = M.register(PointKind())
    yield kind
    M.unregister("point")


def test_a_kind_defined_only_here_registers_and_is_listed(point_kind, tmp_path):
    with pytest.raises(ValueError, match="already registered"):
        M.register(PointKind())
    assert "point" in M.names() and any(k["name"] == "point" and k["title"] == "a point" for k in M.kinds())
    s = make_state(tmp_path, realtime=False, start=False)
    try:
        with client_for(s) as c:
            assert [k["name"] for k in c.get("/api/mission-kinds").json()] == M.names() and "point" in M.names()
            doc = {"name": "here", "kind": "point", "x_m": 0.5, "y_m": 0.0, "height_m": 1.0}
            assert c.post("/api/missions", json=doc, headers=auth()).json() == {"stored": "here", "kind": "point"}
            listed = {m["name"]: m for m in c.get("/api/missions").json()}
            assert listed["here"]["label"] == "hold at (0.5, 0.0)"
            r = c.post("/api/missions", json={**doc, "name": "far", "x_m": 9.0}, headers=auth())
            assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["x_m"]     # its own zone check
            r = c.get("/api/missions/here/plan")
            assert r.status_code == 422 and "a test kind" in r.json()["detail"][0]["msg"]
            h = control(c)
            r = c.post("/api/vehicle/arm", json={"mission": "here"}, headers=h)
            assert r.status_code == 200, r.text
            assert s.session.waypoints == [Waypoint(0.5, 0.0, 1.0, 0.0, 5.0)] and s.session.feeder is None
            ov = c.get("/api/mission/overview").json()
            assert ov["kind"] == "point" and ov["view"]["draws"] == ["waypoints"]
    finally:
        s.session.stop()
    M.unregister("point")
    with pytest.raises(M.UnknownKind):
        M.kind_named("point")
