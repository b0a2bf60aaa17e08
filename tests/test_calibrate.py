"""Calibration (sim/diagnosis/calibrate.py, `qball calibrate`): a vehicle's own parameters from its good flights.

The "real" vehicle here is the Qball-X4 of the simulator with its own
differences from the vehicle file: 100 g heavier (markers, another battery),
rotor gains +3 / -2 / 0 / +1 %, a gyro offset of 0.01 and -0.005 rad/s.  Three
good flights calibrate it; a fourth flight of the same vehicle with rotor 3
8 % weaker is then diagnosed against the calibrated file: the only change
reported is rotor 3 (the uncalibrated file would report the vehicle's own
differences too).
"""
import json

import numpy as np
import pytest

from backend.cli import main
from sim.config import CONFIG_DIR, load_sim_config
from sim.control.gains import gains_for
from sim.diagnosis import diagnose
from sim.diagnosis.canonical import apply_effects
from sim.diagnosis.generate import fly, load_generator_config
from sim.recording import write_recording

OWN = {"mass_error": {"mass_kg": 1.5}, "motor_gain_mismatch": {"d1": 0.03, "d2": -0.02, "d3": 0.0, "d4": 0.01},
       "gyro_bias": {"bx": 0.01, "by": -0.005, "bz": 0.0}}


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    d = tmp_path_factory.mktemp("cal")
    base = load_sim_config()
    gains = gains_for(base.vehicle)
    mission = load_generator_config().mission
    paths = []
    for s in (11, 12, 13):
        p = d / f"good_{s}.csv"
        write_recording(p, fly(mission, apply_effects(base, OWN), gains, seed=s).without_truth())
        paths.append(p)
    worn = {**OWN, "motor_gain_mismatch": {"d1": 0.03, "d2": -0.02, "d3": -0.08, "d4": 0.01}}
    bad = d / "rotor3_worn.csv"
    write_recording(bad, fly(mission, apply_effects(base, worn), gains, seed=21).without_truth())
    return d, paths, bad


@pytest.mark.slow
def test_calibrate_then_diagnose_names_only_what_changed(flights):
    d, paths, bad = flights
    out = d / "my_qball.yaml"
    code = main(["calibrate", *map(str, paths), "--vehicle", str(CONFIG_DIR / "vehicle" / "qball_x4.yaml"),
                 "--out", str(out), "--json", str(d / "cal.json"), "--quiet"])
    assert code == 0
    cal = json.loads((d / "cal.json").read_text())
    fitted = cal["fitted"]
    assert fitted["mass_error"]["mass_kg"] == pytest.approx(1.5, abs=0.02)
    for i, true in enumerate((0.03, -0.02, 0.0, 0.01), 1):
        assert fitted["motor_gain_mismatch"][f"d{i}"] == pytest.approx(true, abs=0.01)
    assert fitted["gyro_bias"]["bx"] == pytest.approx(0.01, abs=0.002)
    # held out: each flight is fitted better by the vehicle calibrated on the other two than by the file
    for v in cal["validation"]:
        assert v["calibrated_on_others"]["acc_rmse"] < 0.2 * v["nominal"]["acc_rmse"]
        assert v["calibrated_on_others"]["ang_acc_rmse"] < 0.2 * v["nominal"]["ang_acc_rmse"]
    # the calibrated file is a vehicle file the diagnosis takes
    res = diagnose(__import__("sim.recording", fromlist=["read_recording"]).read_recording(bad), out)
    assert [f["effect"] for f in res["findings"]] == ["motor_gain_mismatch"], res["findings"]
    p = res["findings"][0]["parameters"]
    assert p["d3"] == pytest.approx(-0.08, abs=0.015)
    assert max(abs(p["d1"]), abs(p["d2"]), abs(p["d4"])) < 0.015
    assert res["verdict"] == "explained"


def test_calibrate_needs_two_flights(flights, capsys):
    d, paths, _ = flights
    code = main(["calibrate", str(paths[0]), "--vehicle", str(CONFIG_DIR / "vehicle" / "qball_x4.yaml"),
                 "--out", str(d / "x.yaml"), "--quiet"])
    assert code == 2
    assert "at least two known-good flights" in capsys.readouterr().err
