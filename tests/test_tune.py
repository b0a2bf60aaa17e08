"""`qball tune`: gains from a flight (sim/control/tuning.py, backend/tuning.py, backend/commands/tune.py).

The proof flies a vehicle that differs from its file (16 % heavier, 50 % more inertia, motors 40 % slower:
hidden physics of the simulator, the flight software keeps the file), tunes from that recording against the
file, and flies again with the proposed gains on the same seed.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sim.config import CONFIG_DIR, load_sim_config, load_vehicle
from sim.control.gains import load_gains
from sim.control.stability import attitude_loop, _lqr_on_plant, flight_loops, loop_margins, margins

QBALL = CONFIG_DIR / "vehicle" / "qball_x4.yaml"
CF = CONFIG_DIR / "vehicle" / "crazyflie21.yaml"


def qball(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "backend.cli", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, timeout=600)


def heavy_config(tmp: Path) -> Path:
    """The Qball-X4 file flying a unit 16 % heavier, with 50 % more inertia and motors 40 % slower."""
    p = tmp / "heavy.yaml"
    p.write_text(f"vehicle: {{include: {QBALL}}}\n"
                 "environment:\n"
                 "  mass_error: {enabled: true, mass_kg: 1.624}\n"
                 "  inertia_error: {enabled: true, jxx: 0.045, jyy: 0.045, jzz: 0.06}\n"
                 "  motor_lag_mismatch: {enabled: true, omega_rad_s: [9.0, 9.0, 9.0, 9.0]}\n")
    return p


def fly(tmp: Path, name: str, *extra) -> dict:
    out = tmp / f"{name}.csv.gz"
    r = qball("sim", "scenario1", "--out", out, "--seed", 1, "--no-figures", *extra)     # the figures are not judged
    assert r.returncode == 0, r.stderr
    return {"rec": out, **json.loads((tmp / f"{name}.metrics.json").read_text())}


@pytest.mark.parametrize("vehicle", [QBALL, CF])
def test_lqr_on_its_own_vehicle_is_the_state_space_loop(vehicle):
    """The transfer-function LQR (file's design flying a plant) equals the state-space loop when plant == file."""
    v, g = load_vehicle(vehicle), load_gains(load_vehicle(vehicle).gains_file)
    for axis in ("roll", "pitch"):
        _, (tn, td) = attitude_loop(g, v, axis)
        _, (pn, pd) = _lqr_on_plant(g, v, v, axis)
        w = np.logspace(-2, 3, 50) * 1j
        np.testing.assert_allclose(np.polyval(tn[::-1], w) / np.polyval(td[::-1], w),
                                   np.polyval(pn[::-1], w) / np.polyval(pd[::-1], w), rtol=1e-6)
    # the other loops are the file's when the plant is the file
    for a, b in zip(loop_margins(g, v), loop_margins(g, v, v)):
        if "LQR" not in a.name:
            assert a.phase_margin_deg == pytest.approx(b.phase_margin_deg)


def test_slower_motors_cost_the_attitude_loop_phase():
    """Physics: the same LQR on motors 40 % slower and 50 % more inertia crosses over lower with less phase margin."""
    from sim.control.tuning import plant_vehicle

    v, g = load_vehicle(QBALL), load_gains()
    tmp = Path(__import__("tempfile").mkdtemp())
    plant = plant_vehicle(load_sim_config(heavy_config(tmp)))
    assert plant.airframe.mean_bandwidth_rad_s == pytest.approx(9.0)
    assert plant.airframe.channel_gain[1, 1] / plant.jxx_kgm2 == pytest.approx(48.0 / 0.045)
    nom = {m.name: m for m in loop_margins(g, v, v)}["pitch loop (LQR)"]
    heavy = {m.name: m for m in loop_margins(g, v, plant)}["pitch loop (LQR)"]
    assert heavy.crossover_rad_s < nom.crossover_rad_s
    assert heavy.phase_margin_deg < nom.phase_margin_deg


def test_step_figures_of_a_second_order_loop():
    """A loop w^2 / (s (s + 2 zeta w)) closes to the standard second order: overshoot exp(-pi zeta / sqrt(1-zeta^2))."""
    from sim.control.stability import Loop
    from sim.control.tuning import step_figures

    w, z = 2.0, 0.5
    loop = Loop("test", np.array([w * w]), np.array([0.0, 2 * z * w, 1.0]), (), np.array([w * w]))
    st = step_figures(loop)
    assert st["overshoot_pct"] == pytest.approx(100 * np.exp(-np.pi * z / np.sqrt(1 - z * z)), abs=0.2)
    assert st["settling_s"] == pytest.approx(2.8, abs=0.4)      # about 3 / (zeta w) for a 5 % band


def test_lqr_controller_is_refused_in_words(tmp_path, capsys):
    from backend.cli import main

    assert main(["tune", str(tmp_path / "none.csv"), "--vehicle", str(QBALL), "--out", str(tmp_path / "g.yaml"),
                 "--controller", "lqr"]) != 0
    err = capsys.readouterr().err
    assert "lqr" in err.lower() and "Traceback" not in err, err


def test_bad_targets_name_the_field(tmp_path):
    from backend.tuning import TuneError, tune_from_recordings

    t = tmp_path / "targets.yaml"
    t.write_text((CONFIG_DIR / "tuning" / "targets.yaml").read_text().replace("phase_margin_min_deg: 30.0",
                                                                              "phase_margin_min_deg: -3", 1))
    with pytest.raises(TuneError, match="phase_margin_min_deg"):
        tune_from_recordings([tmp_path / "x.csv"], QBALL, targets_file=t)


def test_hover_gives_no_position_proposal_and_says_why(tmp_path):
    """A hover flight does not move the position set point: the position and heading loops are named and kept."""
    from sim.control.tuning import excitation_problems, load_targets
    from sim.readers import read_recording

    from backend.cli import main

    out = tmp_path / "hover.csv"      # in this process, no figures, not gzipped: the recording is what is judged
    assert main(["sim", "hover", "--out", str(out), "--seed", "3", "--duration", "20", "--no-figures"]) == 0
    rec = read_recording(out).without_truth()
    why = excitation_problems([rec], load_targets().excitation)
    assert "position" in why and "set point never moves" in why["position"]
    assert "heading" in why
    assert "height" not in why          # the take-off to the hover height is a height step


@pytest.mark.slow
def test_tuning_the_heavy_vehicle_flies_better_with_margins(tmp_path):
    """The proof: identify from the heavy unit's flight, tune against the file, fly again with the same seed."""
    heavy = heavy_config(tmp_path)
    shipped = fly(tmp_path, "shipped", "--config", heavy)
    gains, report = tmp_path / "tuned.yaml", tmp_path / "tuned.json"
    r = qball("tune", shipped["rec"], "--vehicle", QBALL, "--out", gains, "--json", report, "--quiet")
    assert r.returncode == 0, r.stderr
    rep = json.loads(report.read_text())
    fit = rep["identified"]["fitted"]
    # identification (thrust / mass and moment / inertia, the mass held at the file's): 1.4 / 1.624 - 1 = -0.138
    assert np.mean(list(fit["motor_gain_mismatch"].values())) == pytest.approx(1.4 / 1.624 - 1, abs=0.01)
    assert fit["inertia_error"]["jxx"] == pytest.approx(0.045 * 1.4 / 1.624, rel=0.05)
    assert np.mean(list(fit["motor_lag_mismatch"].values())) == pytest.approx(9.0, rel=0.05)
    # scenario 1 never turns: the heading loop is named and kept
    assert not next(d for d in rep["decisions"] if d["loop"] == "heading")["tuned"]
    assert "heading" in rep["not_excited"]
    assert rep["interlocks"] == []
    # the margins, on the heavy vehicle as it really is (not the identified one) and on the file
    from sim.control.tuning import load_targets, plant_vehicle
    t = load_targets()
    g, v = load_gains(gains), load_vehicle(QBALL)
    truth = plant_vehicle(load_sim_config(heavy))
    for m in loop_margins(g, v, truth):
        assert m.stable, m.name
        if m.name.startswith("position loop"):
            assert m.phase_margin_deg >= t.position.phase_margin_min_deg - 1.0, m
    tuned = fly(tmp_path, "tuned", "--config", heavy, "--gains", gains)
    assert tuned["rms_cross_track_error_m"] <= 0.7 * shipped["rms_cross_track_error_m"]
    assert tuned["max_cross_track_error_m"] <= 0.8 * shipped["max_cross_track_error_m"]


@pytest.mark.slow
def test_tuning_the_nominal_qball_raises_the_position_margin(tmp_path):
    from sim.control.tuning import load_targets

    shipped = fly(tmp_path, "shipped")
    gains = tmp_path / "tuned.yaml"
    r = qball("tune", shipped["rec"], "--vehicle", QBALL, "--out", gains, "--quiet")
    assert r.returncode == 0, r.stderr
    v = load_vehicle(QBALL)
    before = {m.name: m for m in loop_margins(load_gains(), v)}["position loop x (Quanser PID)"]
    after = {m.name: m for m in loop_margins(load_gains(gains), v)}["position loop x (Quanser PID)"]
    assert before.phase_margin_deg == pytest.approx(7.2, abs=0.1)
    assert after.phase_margin_deg >= load_targets().position.phase_margin_min_deg
    tuned = fly(tmp_path, "tuned", "--gains", gains)
    assert tuned["rms_cross_track_error_m"] <= shipped["rms_cross_track_error_m"]
    assert tuned["max_cross_track_error_m"] <= 1.1 * shipped["max_cross_track_error_m"]
