"""QGroundControl .plan fidelity: take-off, land, holds and the mission's end both ways; export -> import ->
export identical (a hypothesis property); the imported mission flies the same path with the same seed;
what the station cannot honour refused in words, or dropped with each item named."""
import json
import math

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings, strategies as st

from backend.cli import main
from sim.missions import convert_plan, mission_to_plan, plan_to_mission
from sim.missions.qgc_plan import CMD_NAV_LAND, CMD_NAV_LOITER_UNLIM, CMD_NAV_TAKEOFF, WGS84_A_M, PlanError
from sim.config import validate
from sim.mission import WaypointMission, load_waypoint_mission

coord = st.floats(-4, 4, allow_nan=False, allow_infinity=False)
height = st.floats(0.05, 3, allow_nan=False, allow_infinity=False)
heading = st.floats(-180, 180, allow_nan=False, allow_infinity=False)
wait = st.floats(0, 60, allow_nan=False, allow_infinity=False)
waypoint = st.fixed_dictionaries({"x_m": coord, "y_m": coord, "height_m": height, "heading_deg": heading,
                                   "wait_s": wait})
missions = st.fixed_dictionaries({
    "name": st.from_regex(r"[a-z][a-z0-9_]{0,12}", fullmatch=True),
    "description": st.text(st.characters(codec="utf-8", exclude_categories=["Cs"]), max_size=30),
    "waypoints": st.lists(waypoint, min_size=1, max_size=8),
    "throttle_up_s": st.floats(0, 5, allow_nan=False),
    "duration_s": st.floats(1, 600, allow_nan=False),
    "land_at_end": st.sampled_from([None, True, False]),
    "start_position_m": st.tuples(coord, coord).map(lambda xy: [xy[0], xy[1], 0.0]),
})


def model(doc) -> dict:
    return validate(WaypointMission, doc, "mission").model_dump(mode="json")


def through_file(plan: dict) -> dict:
    return json.loads(json.dumps(plan))         # what a file written and read again holds


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(doc=missions, frame=st.sampled_from([1, 4]))
def test_export_import_export_is_identical(doc, frame):
    m = model(doc)
    plan = through_file(mission_to_plan(m, frame))
    back = model(plan_to_mission(plan, m["name"]))
    assert back == m                                        # the same mission, land_at_end and holds included
    assert through_file(mission_to_plan(back, frame)) == plan   # and the same file again


def test_the_end_of_a_mission_maps_both_ways():
    base = load_waypoint_mission("scenario1").model_dump(mode="json")
    assert base["land_at_end"] is None
    for end, last in ((None, 16), (True, CMD_NAV_LAND), (False, CMD_NAV_LOITER_UNLIM)):
        items = mission_to_plan({**base, "land_at_end": end})["mission"]["items"]
        assert items[0]["command"] == CMD_NAV_TAKEOFF and items[-1]["command"] == last
        # the take-off climbs over the start to the first waypoint's height (NED: z Down)
        assert items[0]["params"][4:7] == [0.0, 0.0, -0.5]
        assert plan_to_mission(through_file({"fileType": "Plan", "mission": {"items": items}}), "x")["land_at_end"] is end
    # the holds ride on each waypoint (params[0])
    items = mission_to_plan(base)["mission"]["items"]
    assert [i["params"][0] for i in items[1:]] == [10.0, 12.0, 12.0]


def item(cmd, x=None, y=None, z=None, p1=0, frame=1, yaw=None):
    return {"type": "SimpleItem", "command": cmd, "frame": frame, "params": [p1, 0, 0, yaw, x, y, z]}


def plan_of(*items):
    return {"fileType": "Plan", "version": 1, "mission": {"items": list(items)}}


def test_a_plan_as_qgroundcontrol_writes_it():
    # take-off to 1 m (higher than the first waypoint), a timed hold at the waypoint, a camera trigger, land
    doc, notes = convert_plan(plan_of(item(22, 0.5, 0.0, -1.0), item(16, 1.0, 0.0, -0.5, p1=2),
                                      item(19, p1=5), item(206, 0, 0, 0, frame=2),
                                      item(21, 1.0, 0.0, 0.0)), "q")
    assert doc["start_position_m"] == [0.5, 0.0, 0.0] and doc["land_at_end"] is True
    # the take-off's height is not the first waypoint's: a waypoint over the start at 1 m comes first
    assert [(w["x_m"], w["height_m"], w["wait_s"]) for w in doc["waypoints"]] == [(0.5, 1.0, 0.0), (1.0, 0.5, 7.0)]
    assert notes == ["mission.items[3]: command 206 (DO_SET_CAM_TRIGG_DIST) dropped (it does not move the vehicle, "
                     "and the station does not act on it)"]
    # a hold somewhere else is a waypoint there with that wait
    doc, _ = convert_plan(plan_of(item(16, 0, 0, -0.5), item(19, 1, 0, -0.5, p1=4), item(17)), "h")
    assert doc["waypoints"][1]["wait_s"] == 4.0 and doc["land_at_end"] is False


def test_a_global_frame_needs_the_labs_origin():
    lat0, lon0, alt0 = 47.3977, 8.5456, 488.0
    # 1 m North, 2 m East, 1.5 m up of the origin (small angles: d = R * dangle; WGS84 radii at that latitude)
    s = math.sin(math.radians(lat0))
    rn = WGS84_A_M * (1 - 6.69437999014e-3) / (1 - 6.69437999014e-3 * s * s) ** 1.5
    re = WGS84_A_M / math.sqrt(1 - 6.69437999014e-3 * s * s) * math.cos(math.radians(lat0))
    lat, lon = lat0 + math.degrees(1.0 / rn), lon0 + math.degrees(2.0 / re)
    plan = plan_of(item(16, lat, lon, alt0 + 1.5, frame=0), item(16, lat, lon, 1.5, frame=3))
    with pytest.raises(PlanError, match=r"items\[0\]\.frame.*origin"):
        plan_to_mission(plan, "g")
    doc = plan_to_mission(plan, "g", origin=(lat0, lon0, alt0))
    for w in doc["waypoints"]:     # AMSL altitude less the origin's; a relative one as it is; y is West
        assert w["x_m"] == pytest.approx(1.0, abs=1e-6) and w["y_m"] == pytest.approx(-2.0, abs=1e-6)
        assert w["height_m"] == pytest.approx(1.5, abs=1e-9)
    with pytest.raises(PlanError, match="origin: latitude"):
        plan_to_mission(plan, "g", origin=(123.0, 0.0))


def fly_like_the_station(m: WaypointMission, seconds: float, seed: int):
    """The flight the station flies (its settings decide a null land_at_end), for `seconds` of stick up."""
    from backend.interlocks import land_at_end
    from backend.settings import load_settings
    from sim.config import load_sim_config
    from sim.control.gains import gains_for
    from sim.flight import Flight
    from sim.mission import mission_configs

    sim = load_sim_config()
    sim, gains = mission_configs(m, sim, gains_for(sim.vehicle))
    f = Flight(sim, gains, m.waypoint_list(), seed=seed, land_at_end=land_at_end(m, load_settings().interlocks),
               start_position=tuple(m.start_position_m))
    rows = []
    for ticks, throttle in m.throttle_phases(seconds, f.dt):
        f.set_input("throttle", throttle)
        if ticks:
            rows.append(f.run(ticks * f.dt))
    return np.vstack(rows)


@pytest.mark.parametrize("end", [None, True, False])
def test_the_imported_mission_flies_the_same_path(tmp_path, end):
    """scenario1 shortened to a hover and one leg, exported and imported by the CLI, flown with the same seed."""
    m0 = load_waypoint_mission("scenario1").model_dump(mode="json")
    m0.update(land_at_end=end, waypoints=[{**w, "wait_s": 2.0} for w in m0["waypoints"][:2]])
    src = tmp_path / "short.yaml"
    src.write_text(yaml.safe_dump(m0))
    assert main(["mission", "export", str(src), "--plan", str(tmp_path / "short.plan")]) == 0
    assert main(["mission", "import", str(tmp_path / "short.plan"), "--out", str(tmp_path / "back.yaml")]) == 0
    a = fly_like_the_station(load_waypoint_mission(str(src)), 24.0, seed=7)
    b = fly_like_the_station(load_waypoint_mission(str(tmp_path / "back.yaml")), 24.0, seed=7)
    assert np.array_equal(a, b, equal_nan=True)
    # 24 s reach the mission's end: a flight that ends otherwise differs (the copy that hovered on, issue 24)
    other = fly_like_the_station(WaypointMission(**{**m0, "land_at_end": end is False}), 24.0, seed=7)
    assert not np.array_equal(a, other, equal_nan=True)


def test_cli_import_names_each_dropped_item_and_the_origin(tmp_path, capsys):
    f = tmp_path / "cam.plan"
    f.write_text(json.dumps(plan_of(item(16, 0, 0, -0.5), item(2000, frame=2), item(21))))
    assert main(["mission", "import", str(f), "--out", str(tmp_path / "cam.yaml")]) == 0
    out = capsys.readouterr().out
    assert "note: mission.items[1]: command 2000 (IMAGE_START_CAPTURE) dropped" in out and "lands at the end" in out
    g = tmp_path / "geo.plan"
    g.write_text(json.dumps(plan_of(item(16, 47.0, 8.0, 1.0, frame=3))))
    assert main(["mission", "import", str(g), "--out", str(tmp_path / "g.yaml")]) == 2
    err = capsys.readouterr().err
    assert "items[0].frame" in err and "--origin" in err and err.count(str(g)) == 1
    assert main(["mission", "import", str(g), "--out", str(tmp_path / "g.yaml"), "--origin", "47,8,400"]) == 0
    assert main(["mission", "import", str(g), "--out", str(tmp_path / "g.yaml"), "--origin", "north"]) == 2
    assert "--origin" in capsys.readouterr().err
