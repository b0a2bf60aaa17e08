"""`qball plan` end to end: JSON keys, figures, CSV; bad input is one line and exit 2."""
import csv
import json

import pytest

from backend.cli import main

REQUIRED_KEYS = ("feasible", "solve_time_s", "min_clearance_m", "max_tilt_deg", "arrival_time_s", "desired_time_s",
                 "cost_terms", "margins", "iterations", "violations")


def test_plan_thesis_mission_writes_json_figures_and_csv(tmp_path, capsys):
    out_json = tmp_path / "out.json"
    rc = main(["plan", "idvd_obstacle", "--json", str(out_json), "--out", str(tmp_path / "fig")])
    assert rc == 0
    d = json.loads(out_json.read_text())
    for k in REQUIRED_KEYS:
        assert k in d, k
    assert d["feasible"] is True
    assert d["desired_time_s"] == 30.0
    assert abs(d["arrival_time_s"] - 30.0) <= 0.5
    assert d["min_clearance_m"] >= 0.0 and d["max_tilt_deg"] <= 5.0
    for k in ("time", "clearance", "attitude", "thrust", "bounds"):
        assert k in d["cost_terms"]
    for k in ("clearance_m", "tilt_deg", "thrust_n", "bounds_m", "arrival_time_s"):
        assert k in d["margins"]
    for name in ("ground_track", "position_velocity", "attitude_thrust", "view_3d"):
        png = tmp_path / "fig" / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = list(csv.DictReader(open(tmp_path / "fig" / "reference_qball_a.csv")))
    hover = 20.0 * 200
    assert len(rows) >= hover + 29.5 * 200
    assert float(rows[1]["t_s"]) == pytest.approx(0.005)
    assert float(rows[0]["x_m"]) == pytest.approx(-1.5)
    assert float(rows[-1]["x_m"]) == pytest.approx(1.5)
    assert "feasible" in capsys.readouterr().out


def test_plan_by_path_and_exchange(tmp_path):
    from sim.planning.problem import MISSION_DIR

    out_json = tmp_path / "x.json"
    assert main(["plan", str(MISSION_DIR / "idvd_exchange.yaml"), "--json", str(out_json)]) == 0
    d = json.loads(out_json.read_text())
    assert set(d["vehicles"]) == {"qball_a", "qball_b"}
    assert d["margins"]["separation_m"] >= 0.0


@pytest.mark.parametrize("content, needle", [
    (None, "no such mission"),
    ("kind: waypoints\nname: w\n", "not an IDVD mission"),
    ("kind: idvd\nname: [unclosed\n", "not valid YAML"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, content, needle):
    target = "nope_not_a_mission"
    if content is not None:
        target = tmp_path / "m.yaml"
        target.write_text(content)
    rc = main(["plan", str(target), "--json", str(tmp_path / "o.json")])
    err = capsys.readouterr().err
    assert rc == 2
    assert needle in err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_bad_field_names_the_field(tmp_path, capsys):
    from sim.planning.problem import MISSION_DIR

    text = (MISSION_DIR / "idvd_obstacle.yaml").read_text().replace("desired_time_s: 30.0", "desired_time_s: -1")
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    assert main(["plan", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "desired_time_s" in err and "bad.yaml" in err


def test_infeasible_mission_exits_1_with_reason(tmp_path, capsys):
    from sim.planning.problem import MISSION_DIR

    text = (MISSION_DIR / "idvd_obstacle.yaml").read_text().replace("center_m: [0.0, 0.0]", "center_m: [1.5, 0.0]")
    bad = tmp_path / "goal_blocked.yaml"
    bad.write_text(text)
    out_json = tmp_path / "o.json"
    assert main(["plan", str(bad), "--json", str(out_json)]) == 1
    d = json.loads(out_json.read_text())
    assert d["feasible"] is False and d["violations"]
    assert "goal" in capsys.readouterr().out


def test_plan_result_json_round_trip_with_reference():
    """What the server sends: plan_mission() -> PlanResult -> JSON (report, optionally the 200 Hz arrays)."""
    from sim.config import load_sim_config
    from sim.planning import load_mission, plan_mission

    res = plan_mission(load_mission("idvd_obstacle"), load_sim_config())
    d = json.loads(res.to_json(include_reference=True))
    ref = d["references"]["qball_a"]
    n = len(ref["t_s"])
    assert n == len(res.reference)
    for key in ("position_m", "velocity_m_s", "acceleration_m_s2", "jerk_m_s3", "attitude_rad"):
        assert len(ref[key]) == n and len(ref[key][0]) == 3
    assert len(ref["thrust_n"]) == n
    assert d["feasible"] is True and d["vehicles"]["qball_a"]["clearance_m"]
