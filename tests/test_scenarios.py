"""The thesis' flight tests, flown end to end through `qball sim` (sensor noise on)."""
import json
import subprocess
import sys

import pytest

from backend.cli import main

pytestmark = pytest.mark.slow       # the thesis' flights end to end with figures


def qball(*args):
    return main([str(a) for a in args])


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = {}
    for s in ("scenario1", "scenario2", "scenario3"):
        d = tmp_path_factory.mktemp(s)
        assert qball("sim", s, "--out", d, "--seed", 1) == 0
        out[s] = (d, json.loads((d / "metrics.json").read_text()))
    return out


def test_scenario1_cross_track_and_settling(runs):
    d, m = runs["scenario1"]
    # thesis' real flight: maximum cross-track error about 0.1 m (gnc.md)
    assert m["max_cross_track_error_m"] <= 0.1
    legs = [s for s in m["steps"] if s["axis"] in ("x", "y")]
    assert len(legs) == 2 and all(s["settled"] for s in legs)
    for s in m["steps"]:
        assert {"axis", "rise_time_s", "settling_time_s", "overshoot", "steady_state_error"} <= set(s)
    for f in ("recording.csv", "ground_track.png", "position.png", "height.png", "euler_angles.png",
              "rates_accelerations.png", "pwm.png"):
        assert (d / f).exists(), f


def test_scenario2_height_steps_settle_and_mapping(runs):
    _, m = runs["scenario2"]
    z = [s for s in m["steps"] if s["axis"] == "z"]
    assert [round(s["to"], 2) for s in z] == [0.5, 1.0, 1.5, 1.0, 0.5]
    assert all(s["settled"] for s in z)
    assert m["final_fsm_state"] == 6           # landed, motors stopped
    # the Optitrack height error switched on for this mission reproduces the thesis' 0.26 / 0.41 / 0.52 m
    err = {round(h["height_cmd_m"], 1): h["height_error_m"] for h in m["height_mapping"]}
    assert err[0.5] == pytest.approx(0.26, abs=0.03) and err[1.5] == pytest.approx(0.52, abs=0.03)


def test_scenario3_heading_steps_settle(runs):
    _, m = runs["scenario3"]
    yaw = [s for s in m["steps"] if s["axis"] == "yaw"]
    assert len(yaw) == 2 and all(s["settled"] for s in yaw)


def test_scenario4_sweep_one_figure_per_vlimit(tmp_path):
    assert qball("sim", "scenario4", "--out", tmp_path) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    values = [r["vlimit"] for r in m["runs"]]
    assert values == [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]
    for v in values:
        assert (tmp_path / f"ground_track_vlimit_{v:g}.png").exists()
    assert (tmp_path / "recording.csv").exists() and "max_cross_track_error_m" in m


def test_hover_command_writes_recording_with_truth(tmp_path):
    assert qball("sim", "hover", "--duration", 8, "--out", tmp_path, "--seed", 5) == 0
    from sim.readers import read_recording
    rec = read_recording(tmp_path / "recording.csv")
    assert rec["t"][-1] == pytest.approx(8.0 - 0.005)
    assert {"true_x", "true_z", "true_roll", "true_p"} <= set(rec.names)
    assert rec.meta["source"] == "sim" and rec.meta["seed"] == "5"


def test_same_seed_same_flight(tmp_path):
    for k in ("a", "b"):
        assert qball("sim", "hover", "--duration", 4, "--out", tmp_path / k, "--seed", 9, "--no-figures") == 0
    assert (tmp_path / "a" / "recording.csv").read_bytes() == (tmp_path / "b" / "recording.csv").read_bytes()


def test_bad_input_is_one_line_error(tmp_path):
    r = subprocess.run([sys.executable, "-m", "backend.cli", "sim", "nosuch", "--out", str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "unknown mission 'nosuch'" in r.stderr and "Traceback" not in r.stderr
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nkind: waypoints\nduration_s: 5\nwaypoints:\n  - {x_m: 0, y_m: 0, height_m: -1}\n")
    r = subprocess.run([sys.executable, "-m", "backend.cli", "sim", str(bad), "--out", str(tmp_path)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "waypoints.0.height_m" in r.stderr and "Traceback" not in r.stderr
