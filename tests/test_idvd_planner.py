"""The IDVD planner end to end: the thesis mission, seeded variants, obstacle types, infeasible cases, two vehicles."""

import numpy as np
import pytest

from sim.config import ConfigError, load_sim_config, validate
from sim.planning import build_problem, load_mission, plan, plan_mission
from sim.planning.obstacles import signed_distance
from sim.planning.problem import IdvdMission
from sim.planning.variants import family

FAMILY_SEED = 11
FINE_RATE_HZ = 1000.0  # re-check between the 200 Hz samples


@pytest.fixture(scope="module")
def vehicle():
    return load_sim_config().vehicle


def _mission(**changes) -> IdvdMission:
    d = load_mission("idvd_obstacle").model_dump(mode="json")
    d.update(changes)
    return validate(IdvdMission, d)


def _independent_clearance(p, rate_hz=FINE_RATE_HZ) -> float:
    """Min over obstacles of (distance to surface - radius - margin) on a finer grid than the reference."""
    pb = p.problem
    t = np.arange(0.0, p.reference.t[-1], 1.0 / rate_hz)
    pos = p.trajectory.sample_at(t).position
    if pb.obstacles.shape[0] == 0:
        return np.inf
    return min(float(np.min(signed_distance(row, pos))) for row in pb.obstacles) - pb.radius_m - pb.clearance_margin_m


def test_thesis_mission_is_feasible_and_meets_every_limit(vehicle):
    p = plan(build_problem(load_mission("idvd_obstacle"), vehicle))
    r = p.report
    assert r["feasible"], r["infeasible_reason"]
    assert r["min_clearance_m"] >= 0.0
    assert _independent_clearance(p) >= 0.0
    # the 0.4 m cylinder + 0.3 m radius + 0.1 m margin: the path stays 0.8 m from the axis
    assert np.min(np.hypot(p.reference.position[:, 0], p.reference.position[:, 1])) >= 0.8 - 1e-9
    assert r["max_tilt_deg"] <= 5.0
    assert abs(r["arrival_time_s"] - 30.0) <= 0.5
    assert r["thrust_min_n"] >= p.problem.thrust_min_n and r["thrust_max_n"] <= p.problem.thrust_max_n
    for key in ("time", "effort", "clearance", "attitude", "thrust", "bounds"):
        assert key in r["cost_terms"]
    for key in ("clearance", "attitude", "thrust", "bounds", "speed_factor", "separation"):
        assert r["cost_terms"][key] == 0.0  # feasible: zero constraint penalty
    assert r["iterations"] > 0 and r["solve_time_s"] > 0


def test_no_returned_trajectory_crosses_an_obstacle_on_seeded_variants(vehicle):
    n_feasible = 0
    for m in family(12, seed=FAMILY_SEED):
        p = plan(build_problem(m, vehicle))
        fine = _independent_clearance(p)
        if p.feasible:
            n_feasible += 1
            assert fine >= -1e-9, (m.obstacles, fine)
            assert p.report["min_clearance_m"] >= 0.0
        else:
            assert p.report["violations"], "an infeasible plan must say why"
    assert n_feasible >= 11


def test_boxes_spheres_and_several_obstacles(vehicle):
    m = _mission(obstacles=[
        {"type": "box", "center_m": [0.0, 0.0, 1.0], "size_m": [0.5, 0.5, 2.0], "yaw_deg": 30.0},
        {"type": "sphere", "center_m": [-0.6, -0.9, 1.0], "radius_m": 0.2},
        {"type": "cylinder", "center_m": [0.9, 1.4], "radius_m": 0.2},
    ])
    p = plan(build_problem(m, vehicle))
    assert p.feasible, p.report["infeasible_reason"]
    assert len(p.report["clearance_m"]) == 3
    assert all(v >= 0 for v in p.report["clearance_m"].values())
    assert _independent_clearance(p) >= -1e-9


def test_obstacle_covering_the_goal_is_infeasible_and_named(vehicle):
    m = _mission(obstacles=[{"type": "cylinder", "center_m": [1.5, 0.0], "radius_m": 0.4}])
    p = plan(build_problem(m, vehicle))
    assert not p.feasible
    kinds = {v["constraint"] for v in p.report["violations"]}
    assert "clearance" in kinds
    assert "goal" in p.report["infeasible_reason"] and "obstacle 0" in p.report["infeasible_reason"]


def test_impossible_arrival_time_with_the_tilt_limit_is_infeasible_and_named(vehicle):
    m = _mission(desired_time_s=3.0)
    p = plan(build_problem(m, vehicle))
    assert not p.feasible
    kinds = {v["constraint"] for v in p.report["violations"]}
    assert kinds & {"attitude", "arrival_time"}
    # never silently over the limit: whatever was traded is reported
    if p.report["max_tilt_deg"] > 5.0:
        assert "attitude" in kinds
    if abs(p.report["arrival_error_s"]) > 0.5:
        assert "arrival_time" in kinds


def test_non_rest_start_and_goal_states_are_met(vehicle):
    d = load_mission("idvd_obstacle").model_dump(mode="json")
    d["vehicles"][0]["start"] = {"position_m": [-1.5, 0.2, 1.0], "velocity_m_s": [0.1, 0.02, 0.0],
                                 "acceleration_m_s2": [0.01, 0.0, 0.0], "jerk_m_s3": [0.0, 0.001, 0.0]}
    d["vehicles"][0]["goal"] = {"position_m": [1.5, -0.2, 1.2], "velocity_m_s": [0.05, 0.0, 0.0]}
    p = plan(build_problem(validate(IdvdMission, d), vehicle))
    assert p.feasible, p.report["infeasible_reason"]
    s0 = p.reference.state(0)
    assert np.allclose(s0, [[-1.5, 0.2, 1.0], [0.1, 0.02, 0.0], [0.01, 0.0, 0.0], [0.0, 0.001, 0.0]], atol=1e-9)
    assert np.allclose(p.reference.position[-1], [1.5, -0.2, 1.2], atol=1e-9)
    assert np.allclose(p.reference.velocity[-1], [0.05, 0.0, 0.0], atol=1e-9)


def test_exchange_mission_keeps_the_vehicles_apart(vehicle):
    m = load_mission("idvd_exchange")
    res = plan_mission(m, vehicle)
    assert res.feasible, res.report["infeasible_reason"]
    a, b = res.plans
    n = min(len(a.reference), len(b.reference))
    dist = np.linalg.norm(a.reference.position[:n] - b.reference.position[:n], axis=1)
    assert dist.min() >= m.min_separation_m - 1e-9
    assert res.report["margins"]["separation_m"] >= 0.0
    for p in res.plans:
        assert _independent_clearance(p) >= -1e-9


def test_mission_validation_errors_name_file_and_field(tmp_path):
    bad = tmp_path / "bad.yaml"
    text = (load_mission("idvd_obstacle").model_dump_json())
    import json

    d = json.loads(text)
    d["obstacles"][0]["radius_m"] = -0.4
    import yaml

    bad.write_text(yaml.safe_dump(d))
    with pytest.raises(ConfigError) as e:
        load_mission(bad)
    assert "bad.yaml" in str(e.value) and "radius_m" in str(e.value)
    d["obstacles"][0]["radius_m"] = 0.4
    d["kind"] = "waypoints"
    bad.write_text(yaml.safe_dump(d))
    with pytest.raises(ConfigError, match="kind"):
        load_mission(bad)
    d["kind"] = "idvd"
    d["vehicles"].append(dict(d["vehicles"][0], name="qball_b"))
    bad.write_text(yaml.safe_dump(d))
    with pytest.raises(ConfigError, match="min_separation_m"):
        load_mission(bad)
    with pytest.raises(ConfigError, match="no such mission"):
        load_mission("does_not_exist")
