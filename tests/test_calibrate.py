"""Calibration (sim/diagnosis/calibrate.py, `qball calibrate`): a vehicle's own parameters from its good flights.

The "real" vehicle here is the Qball-X4 of the simulator with its own
differences from the vehicle file: 100 g heavier (markers, another battery),
rotor gains +3 / -2 / 0 / +1 %, a gyro offset of 0.01 and -0.005 rad/s.  Three
good flights calibrate it, with its weighed mass; a fourth flight of the same
vehicle with rotor 3 8 % weaker is then diagnosed against the calibrated file:
the only change reported is rotor 3 (the uncalibrated file would report the
vehicle's own differences too).  Unweighed, the mass stays the file's and the
gauge shows: flights measure thrust / mass and moment / inertia only.
"""
import json
from pathlib import Path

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
                 "--out", str(out), "--json", str(d / "cal.json"), "--quiet", "--mass-kg", "1.5"])
    assert code == 0
    cal = json.loads((d / "cal.json").read_text())
    fitted = cal["fitted"]
    assert cal["held"]["mass_kg"] == 1.5 and "thrust / mass" in cal["held"]["why"]
    v0 = load_sim_config().vehicle
    for a in ("jxx", "jyy", "jzz"):                 # the inertia was right: it stays
        assert fitted["inertia_error"][a] == pytest.approx(getattr(v0, f"{a}_kgm2"), rel=0.05)
    for i, true in enumerate((0.03, -0.02, 0.0, 0.01), 1):
        assert fitted["motor_gain_mismatch"][f"d{i}"] == pytest.approx(true, abs=0.01)
    assert fitted["gyro_bias"]["bx"] == pytest.approx(0.01, abs=0.002)
    # held out: each flight is fitted better by the vehicle calibrated on the other two than by the file (with
    # the weighed mass in both, what is left of the accelerometer's misfit is the rotor gains: about half)
    for v in cal["validation"]:
        assert v["calibrated_on_others"]["acc_rmse"] < 0.6 * v["nominal"]["acc_rmse"]
        assert v["calibrated_on_others"]["ang_acc_rmse"] < 0.2 * v["nominal"]["ang_acc_rmse"]
    # the calibrated file is a vehicle file the diagnosis takes
    res = diagnose(__import__("sim.readers", fromlist=["read_recording"]).read_recording(bad), out)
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


@pytest.mark.slow
def test_unweighed_the_thrust_gains_and_inertia_carry_the_mass(flights):
    """Gauge: with the mass held at the file's 1.4 kg for a 1.5 kg vehicle, every (1 + d_i) and the inertia
    come out x 1.4 / 1.5 (specific force (1 + d) F / m and angular acceleration (1 + d) M / J unchanged)."""
    from sim.diagnosis.calibrate import calibrate
    from sim.readers import read_recording
    _, paths, _ = flights
    v0 = load_sim_config().vehicle
    cal = calibrate([read_recording(p) for p in paths[:2]], CONFIG_DIR / "vehicle" / "qball_x4.yaml",
                    effects=("motor_gain_mismatch", "inertia_error", "gyro_bias"))
    k = v0.mass_kg / 1.5
    assert cal.held["mass_kg"] == v0.mass_kg
    for i, true in enumerate((0.03, -0.02, 0.0, 0.01), 1):
        assert 1 + cal.values["motor_gain_mismatch"][f"d{i}"] == pytest.approx((1 + true) * k, abs=0.01)
    for a in ("jxx", "jyy", "jzz"):
        assert cal.values["inertia_error"][a] == pytest.approx(getattr(v0, f"{a}_kgm2") * k, rel=0.04)


NANOBENCH = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "nanobench"


@pytest.mark.slow
@pytest.mark.skipif(not NANOBENCH.is_dir(), reason=f"real flights not found at {NANOBENCH}")
def test_nanobench_calibration_on_one_flight_fits_every_other_better(tmp_path):
    """Real Crazyflie (Vicon): calibrated on B2 rep 1, every other flight fits better held out than with the
    published file; the per-rotor differences repeat across the three B2 repetitions."""
    cf = CONFIG_DIR / "vehicle" / "crazyflie21.yaml"
    others = ["B2_circle_slow_rep2", "B2_circle_slow_rep3", "B3_figure8_medium_rep1", "B5_helix_rep1",
              "B6_linear_ramp_rep1"]
    code = main(["calibrate", str(NANOBENCH / "B2_circle_slow_rep1.csv.gz"), "--vehicle", str(cf),
                 "--out", str(tmp_path / "cf.yaml"), "--json", str(tmp_path / "cal.json"), "--quiet",
                 "--validate", *[str(NANOBENCH / f"{n}.csv.gz") for n in others]])
    assert code == 0
    cal = json.loads((tmp_path / "cal.json").read_text())
    assert len(cal["validation"]) == 5
    for v in cal["validation"]:
        assert v["calibrated_on_others"]["acc_rmse"] < 0.2 * v["nominal"]["acc_rmse"], v["flight"]
        assert v["calibrated_on_others"]["ang_acc_rmse"] < 0.5 * v["nominal"]["ang_acc_rmse"], v["flight"]
    assert "mocap_latency.delay_s" in cal["at_bound"]        # said, not hidden: the IMU lags the Vicon here
    # repeatability: the rotors' differences from their mean, from each repetition alone
    from sim.config import load_vehicle
    from sim.diagnosis.calibrate import calibrate
    from sim.readers import read_recording
    helix = read_recording(NANOBENCH / "B5_helix_rep1.csv.gz", load_vehicle(cf))
    rel = []
    for r in (1, 2, 3):
        rec = read_recording(NANOBENCH / f"B2_circle_slow_rep{r}.csv.gz", load_vehicle(cf))
        c = calibrate([rec], cf, validate=[helix], effects=("motor_gain_mismatch", "inertia_error", "gyro_bias"))
        d = np.array([c.values["motor_gain_mismatch"][f"d{i}"] for i in range(1, 5)])
        rel.append(d - d.mean())
    assert np.std(rel, axis=0).max() < 0.01
