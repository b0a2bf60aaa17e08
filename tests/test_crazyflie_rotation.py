"""Real rotation on the Crazyflie (issue 26 item 7): the drag's moment, and a calibration blind to slow moments.

Two pieces of physics and identification, each checked on synthetic data with a hand-derived or known answer,
then on the real NanoBench flights (skipped without ../shared/data/real):

* The drag acts at the rotor plane, `drag_height_m` above the CG (rotor drag and blade flapping act at the
  rotor hubs: Mahony, Kumar & Corke 2012), so it also gives a moment M = (0, 0, h) x F_drag,B.
* `qball calibrate` fits the rotation's dynamics (inertia, motor lag, drag and its height) with each 2 s
  block's mean angular-acceleration residual removed.  A moment the commands carry but the motion does not
  (NanoBench: below 0.6 Hz the commands' moment is 3-14 times the measured angular acceleration) otherwise
  passes for a larger inertia: the calibration put the inertia on its 5x bound.
"""
from pathlib import Path

import numpy as np
import pytest
import yaml

from sim import layout as L
from sim.config import CONFIG_DIR, load_sim_config, read_vehicle_yaml
from sim.diagnosis.model import rigid_body
from sim.dynamics import derivatives
from sim.recording import Recording
from sim.rotation import quat_from_euler, rotmat_from_quat
from sim.vehicle import vehicle_params

CF = CONFIG_DIR / "vehicle" / "crazyflie21.yaml"
NANOBENCH = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "nanobench"
# Foerster's Crazyflie 2.0 inertia, the diagonal of the vehicle file (controller_lee.c's copy of his matrix)
J_FOERSTER = (1.6571710e-5, 1.6655602e-5, 2.9261652e-5)


def _vehicle_file(tmp_path, **changes) -> Path:
    d = read_vehicle_yaml(CF)
    d.update(changes)
    p = tmp_path / "cf.yaml"
    p.write_text(yaml.safe_dump(d, sort_keys=False))
    return p


def test_the_drag_moment_by_hand():
    """Level, J = (1, 2, 3)e-5 kg m^2, drag 0.01 N per m/s acting 0.02 m above the CG, no thrust.

    Forward at 1 m/s: F_B = (-0.01, 0, 0) N at (0, 0, 0.02) m, M = r x F = (0, 0.02 * -0.01, 0) = (0, -2e-4, 0) N m:
    the nose pitches up (model.md: positive pitch is nose down), q_dot = -2e-4 / 2e-5 = -10 rad/s^2.
    Left at 1 m/s: F_B = (0, -0.01, 0), M = (-0.02 * -0.01, 0, 0) = (2e-4, 0, 0): the left side rises,
    p_dot = 2e-4 / 1e-5 = +20 rad/s^2.  At the CG (h = 0) no moment.
    """
    af = load_sim_config(vehicle=CF).vehicle.airframe
    F = tau = np.zeros((2, 4))
    R = np.broadcast_to(np.eye(3), (2, 3, 3))
    vel = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    J = (1e-5, 2e-5, 3e-5)
    f, wd = rigid_body(F, tau, R, vel, np.zeros((2, 3)), 0.03, J, af, (0.0, 0.0), (0.01, 0.0), (0.0, 0.0),
                       drag_height_m=0.02)
    np.testing.assert_allclose(wd, [[0.0, -10.0, 0.0], [20.0, 0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(f[:, :2], [[-0.01 / 0.03, 0.0], [0.0, -0.01 / 0.03]], atol=1e-12)
    _, wd0 = rigid_body(F, tau, R, vel, np.zeros((2, 3)), 0.03, J, af, (0.0, 0.0), (0.01, 0.0), (0.0, 0.0))
    assert np.all(wd0 == 0.0)


def test_the_simulator_flies_the_same_drag_moment(tmp_path):
    """sim.dynamics.derivatives and the diagnosis model agree on the drag's moment, tilted and moving."""
    cfg = load_sim_config(vehicle=_vehicle_file(tmp_path, drag_height_m=0.03, drag_xy_n_per_m_s=0.012,
                                                drag_z_n_per_m_s=0.02))
    p = vehicle_params(cfg)
    assert p[L.DRAG_H] == 0.03
    rng = np.random.default_rng(5)
    v = cfg.vehicle
    for _ in range(20):
        x = np.zeros(L.NX)
        x[L.Z] = 1.0
        x[L.VX:L.VZ + 1] = rng.normal(0, 0.6, 3)
        x[L.Q0:L.Q3 + 1] = quat_from_euler(*rng.normal(0, 0.3, 3))
        x[L.P:L.R + 1] = rng.normal(0, 0.5, 3)
        xd = np.empty(L.NX)
        derivatives(x, np.zeros(4), np.zeros(3), p, xd)          # motors off: only the drag acts
        R = rotmat_from_quat(*x[L.Q0:L.Q3 + 1])[None]
        _, wd = rigid_body(np.zeros((1, 4)), np.zeros((1, 4)), R, x[None, L.VX:L.VZ + 1], x[None, L.P:L.R + 1],
                           v.mass_kg, (v.jxx_kgm2, v.jyy_kgm2, v.jzz_kgm2), v.airframe, (0.0, 0.0),
                           (0.012, 0.02), (0.0, 0.0), drag_height_m=0.03)
        np.testing.assert_allclose(xd[L.P:L.R + 1], wd[0], rtol=1e-10, atol=1e-12)


def test_the_qball_drag_acts_at_its_cg():
    assert load_sim_config().vehicle.drag_height_m == 0.0
    assert vehicle_params(load_sim_config())[L.DRAG_H] == 0.0


def _settings(trim_block_s):
    from sim.diagnosis.settings import load_settings
    st = load_settings()
    return st.model_copy(update={"calibration": st.calibration.model_copy(update={"trim_block_s": trim_block_s})})


def _fly_crazyflie(vehicle_file, seeds):
    from sim.control.gains import gains_for
    from sim.diagnosis.generate import fly, load_generator_config
    cfg = load_sim_config(vehicle=vehicle_file)
    mission = load_generator_config().mission
    return [fly(mission, cfg, gains_for(cfg.vehicle), seed=s) for s in seeds]


@pytest.mark.slow
def test_calibration_finds_the_drag_height(tmp_path):
    """A simulated Crazyflie whose drag (0.01 N per m/s) acts 0.03 m above its CG, calibrated from the file's
    start of 0.015 m: the height and the drag within 20 %, the inertia within 5 % (the file's is the truth)."""
    from sim.diagnosis.calibrate import calibrate
    true = _vehicle_file(tmp_path, drag_height_m=0.03, drag_xy_n_per_m_s=0.01)
    recs = _fly_crazyflie(true, (1, 2))
    cal = calibrate(recs[:1], CF, validate=recs[1:], settings=_settings(2.0),
                    effects=("motor_gain_mismatch", "inertia_error", "body_drag"))
    assert cal.vehicle["drag_height_m"] == pytest.approx(0.03, rel=0.2)
    assert cal.values["body_drag"]["kxy"] == pytest.approx(0.01, rel=0.2)
    for a, j in zip(("jxx", "jyy", "jzz"), J_FOERSTER):
        assert cal.values["inertia_error"][a] == pytest.approx(j, rel=0.05)


def _with_slow_moment(rec: Recording, amplitude: float = 300.0, freq_hz: float = 0.05) -> Recording:
    """The recorded commands carry a slow roll moment the vehicle did not fly: +a sin(2 pi f t) on the left
    rotors (M3, M4), -a on the right (M1, M2); about 6 rad/s^2 at the file's inertia (300 counts at hover
    change each rotor's thrust by 7.8e-4 N: 4 * 7.8e-4 * 0.0325 / 1.66e-5)."""
    cols = {k: np.asarray(v, float).copy() for k, v in rec.columns.items()}
    s = amplitude * np.sin(2 * np.pi * freq_hz * cols["t"])
    for i, sign in zip((1, 2, 3, 4), (-1.0, -1.0, 1.0, 1.0)):
        cols[f"pwm{i}"] = cols[f"pwm{i}"] + sign * s
    return Recording(cols, dict(rec.meta))


@pytest.mark.slow
def test_a_slow_moment_in_the_commands_does_not_pass_for_inertia():
    """Fitted on the full band the roll inertia comes out about three times too large (NanoBench's pathology);
    with the 2 s trim blocks within 25 % of the truth, and never worse than the full-band fit."""
    from sim.diagnosis.calibrate import calibrate
    recs = [_with_slow_moment(r) for r in _fly_crazyflie(CF, (1, 2))]
    eff = ("motor_gain_mismatch", "inertia_error", "motor_lag_mismatch")
    full = calibrate(recs[:1], CF, validate=recs[1:], settings=_settings(0.0), effects=eff)
    blocked = calibrate(recs[:1], CF, validate=recs[1:], settings=_settings(2.0), effects=eff)
    jf, jb = full.values["inertia_error"]["jxx"], blocked.values["inertia_error"]["jxx"]
    assert jf > 2.0 * J_FOERSTER[0]
    assert jb == pytest.approx(J_FOERSTER[0], rel=0.25)
    for a, j in zip(("jyy", "jzz"), J_FOERSTER[1:]):
        assert blocked.values["inertia_error"][a] == pytest.approx(j, rel=0.1)


@pytest.mark.slow
@pytest.mark.skipif(not NANOBENCH.is_dir(), reason=f"real flights not found at {NANOBENCH}")
def test_nanobench_inertia_is_foersters_and_on_no_bound(tmp_path):
    """Calibrated on B2 rep 1 (validated on rep 2): the inertia within 0.5-2x Foerster's, on no search bound,
    the drag 1-6 cm above the CG; the held-out angular-acceleration residual below the full-band fit's."""
    from sim.config import load_vehicle
    from sim.diagnosis.calibrate import calibrate
    from sim.readers import read_recording
    r1, r2 = (read_recording(NANOBENCH / f"B2_circle_slow_rep{k}.csv.gz", load_vehicle(CF)) for k in (1, 2))
    cal = calibrate([r1], CF, validate=[r2])
    for a, j in zip(("jxx", "jyy", "jzz"), J_FOERSTER):
        assert 0.5 * j <= cal.values["inertia_error"][a] <= 2.0 * j, a
    assert not [b for b in cal.at_bound if b.startswith(("inertia_error", "vehicle."))], cal.at_bound
    assert 0.01 <= cal.vehicle["drag_height_m"] <= 0.06
    old = calibrate([r1], _vehicle_file(tmp_path, drag_height_m=0.0), validate=[r2], settings=_settings(0.0))
    assert cal.validation[0]["calibrated_on_others"]["ang_acc_rmse"] < old.validation[0]["calibrated_on_others"][
        "ang_acc_rmse"]


# ------------------------------------------------------------------ the trim at a replay's start (replay.py)
def _replays(rec, trim_window_s):
    from sim.diagnosis.pipeline import Context
    from sim.diagnosis.replay import run_replays
    from sim.diagnosis.settings import load_settings
    st = load_settings()
    st = st.model_copy(update={"replay": st.replay.model_copy(update={"trim_window_s": trim_window_s})})
    ctx = Context(rec.without_truth(), load_sim_config(vehicle=CF), st)
    r = run_replays(ctx.model, ctx.vocab, lambda t: ctx.vocab.nominal, [], st.replay)
    return r["with_trim"] if trim_window_s else r


def _with_constant_moment(rec: Recording, counts: float) -> Recording:
    """The recorded commands carry a roll moment the vehicle did not fly: +counts on the left rotors (M3, M4),
    -counts on the right (M1, M2), from the start; 200 counts at hover are about 4 rad/s^2 at the file's inertia
    (see _with_slow_moment), 0.5 * 4 * 0.5^2 = 0.5 rad = 29 deg over a 0.5 s replay."""
    cols = {k: np.asarray(v, float).copy() for k, v in rec.columns.items()}
    for i, sign in zip((1, 2, 3, 4), (-1.0, -1.0, 1.0, 1.0)):
        cols[f"pwm{i}"] = cols[f"pwm{i}"] + sign * counts
    return Recording(cols, dict(rec.meta))


@pytest.fixture(scope="module")
def cf_flight():
    return _fly_crazyflie(CF, (3,))[0]


def test_a_clean_flight_has_no_trim_to_take(cf_flight):
    """A simulated Crazyflie flown by the file's own model: the trim taken before each start is near zero, so
    the replays with it are as good as without (within 0.5 deg RMSE, both small)."""
    rec = cf_flight
    plain, trimmed = _replays(rec, 0.0), _replays(rec, 1.0)
    assert plain["replays"] >= 5
    assert plain["attitude_rmse_deg"] < 3.0
    assert abs(trimmed["attitude_rmse_deg"] - plain["attitude_rmse_deg"]) < 0.5


def test_a_moment_the_commands_carry_is_taken_as_the_start_trim(cf_flight):
    """Commands that carry a constant roll moment the vehicle never flew (a trim the model lacks): the plain
    replay integrates it (29 deg by hand, _with_constant_moment), the replay that takes the trim over the second
    before each start flies within 1.5 deg of the clean flight's replay."""
    rec = cf_flight
    clean = _replays(rec, 1.0)["attitude_rmse_deg"]
    biased = _with_constant_moment(rec, 200.0)
    plain, trimmed = _replays(biased, 0.0)["attitude_rmse_deg"], _replays(biased, 1.0)["attitude_rmse_deg"]
    assert 20.0 < plain < 40.0
    assert trimmed < clean + 1.5


@pytest.mark.slow
@pytest.mark.skipif(not NANOBENCH.is_dir(), reason=f"real flights not found at {NANOBENCH}")
def test_nanobench_held_out_replay_with_the_trim(tmp_path):
    """Calibrated on the B2 circles (reps 1 and 2), the helix B5 held out: taking the vehicle's trim at each start
    removes at least a quarter of the plain replay's attitude error (leave-one-out on five flights: 17.9 -> 8.6 deg,
    EXPERIMENTS "Crazyflie rotation")."""
    from sim.config import load_vehicle
    from sim.diagnosis.calibrate import calibrate, calibrated_vehicle
    from sim.diagnosis.pipeline import Context, load_vehicle_config
    from sim.diagnosis.replay import run_replays
    from sim.diagnosis.settings import load_settings
    from sim.readers import read_recording
    veh = load_vehicle(CF)
    train = [read_recording(NANOBENCH / f"B2_circle_slow_rep{k}.csv.gz", veh) for k in (1, 2)]
    cal = calibrate(train, CF, leave_one_out=False)
    out = tmp_path / "cf.yaml"
    calibrated_vehicle(cal, CF, out)
    st = load_settings()
    ctx = Context(read_recording(NANOBENCH / "B5_helix_rep1.csv.gz", veh).without_truth(), load_vehicle_config(out), st)
    rep = run_replays(ctx.model, ctx.vocab, lambda t: ctx.vocab.nominal, [], st.replay)
    assert rep["with_trim"]["replays"] >= 0.9 * rep["replays"]
    assert rep["with_trim"]["attitude_rmse_deg"] < 0.75 * rep["attitude_rmse_deg"]


# ------------------------------------------------------------------ the trim's drift against the loop (replay.py)
def _replays_drift(rec, vehicle_file, trim_window_s=1.0, loop_time_constant_s=1.0 / 6.0, loop_gain_window_s=None):
    """Plain, with_trim and with_trim_drift replays of rec against the vehicle file (the share's window the
    settings file's unless given)."""
    from sim.diagnosis.pipeline import Context
    from sim.diagnosis.replay import run_replays
    from sim.diagnosis.settings import load_settings
    st = load_settings()
    gain = {} if loop_gain_window_s is None else {"loop_gain_window_s": loop_gain_window_s}
    st = st.model_copy(update={"replay": st.replay.model_copy(update={
        "trim_window_s": trim_window_s, "loop_time_constant_s": loop_time_constant_s, **gain})})
    ctx = Context(rec.without_truth(), load_sim_config(vehicle=vehicle_file), st)
    r = run_replays(ctx.model, ctx.vocab, lambda t: ctx.vocab.nominal, [], st.replay)
    return r["attitude_rmse_deg"], r["with_trim"]["attitude_rmse_deg"], r["with_trim_drift"]["attitude_rmse_deg"]


def test_a_clean_flight_has_no_drift_to_take(cf_flight):
    """The file's own simulated flight: the drifting trim claims no improvement it cannot have (within 0.5 deg
    of the plain replay, all small)."""
    plain, trim, drift = _replays_drift(cf_flight, CF)
    assert plain < 3.0
    assert abs(drift - plain) < 0.5
    assert abs(trim - plain) < 0.5


@pytest.mark.slow
def test_a_disturbance_the_loop_cancels_is_flown_with_the_commands(tmp_path):
    """The simulator flies a Crazyflie whose drag (0.01 N per m/s) acts 0.03 m above its CG (the real one's
    calibrated values): a moment that follows the velocity, which the closed loop cancels and the commands carry.
    Replayed against a vehicle file without that height (the model lacks the moment; 23.6 deg plain, 15.1 with
    the constant start trim, 0.4 against the truth when written), the trim drifting against the loop (1/6 s)
    takes a share of the moment (0.50/0.63 roll/pitch, regressed over the whole airborne flight before each
    start) and 11.0 deg: at least a sixth of the trim's error goes, and it claims no more than the truth.  The
    share is the loop's and the model's, not a state: regressed over the last 5 s only (0.44/0.56) it is
    noisier and the replay worse (11.8 deg)."""
    (tmp_path / "true").mkdir()
    (tmp_path / "model").mkdir()
    true = _vehicle_file(tmp_path / "true", drag_height_m=0.03, drag_xy_n_per_m_s=0.01)
    rec = _fly_crazyflie(true, (4,))[0]
    model = _vehicle_file(tmp_path / "model", drag_height_m=0.0, drag_xy_n_per_m_s=0.01)
    plain, trim, drift = _replays_drift(rec, model, loop_gain_window_s=0.0)
    clean = _replays_drift(rec, true)[0]
    assert plain > trim > clean + 5.0
    assert clean < drift < trim - (trim - clean) / 6.0
    assert drift < _replays_drift(rec, model, loop_gain_window_s=5.0)[2]


def test_the_share_is_regressed_on_the_rows_before_the_start():
    """replay._pre_start: the loop rows of the start's segment before it (less the derivative's half window),
    the last `rows` of them, or all of the segment's with rows 0 (the whole airborne flight so far)."""
    from types import SimpleNamespace
    from sim.diagnosis.replay import _pre_start
    model = SimpleNamespace(sig=SimpleNamespace(grid=SimpleNamespace(segments=[(0, 100), (100, 300)])),
                            h_rot=np.ones(5))
    ks = np.array([1, 2, 50, 98, 101, 150, 190, 196, 197, 198, 250])
    mm = np.column_stack([ks, -ks]).astype(float)
    loop_rows = (ks, mm, 2.0 * mm)
    m, r = _pre_start(model, loop_rows, 200, 0)          # segment 2, before 200 - 2
    assert m[:, 0].tolist() == [101, 150, 190, 196, 197] and np.array_equal(r, 2.0 * m)
    m, _ = _pre_start(model, loop_rows, 200, 10)         # the last 10 rows: 190 .. 197
    assert m[:, 0].tolist() == [190, 196, 197]
    m, _ = _pre_start(model, loop_rows, 99, 0)           # segment 1 never reaches into segment 2
    assert m[:, 0].tolist() == [1, 2, 50]


# ------------------------------------------------------------------ the yaw gauge (calibrate.yaw_gauge)
def test_the_yaw_gauge_by_hand():
    """A fitted jzz above jxx + jyy is held at the file's share of jxx + jyy, the torque scaled by held / fitted
    (the same torque / jzz); a rigid body's fit is left as it is."""
    from types import SimpleNamespace
    from sim.diagnosis.calibrate import yaw_gauge
    veh = SimpleNamespace(jxx_kgm2=1.0, jyy_kgm2=1.0, jzz_kgm2=1.6)
    ok = {"inertia_error": {"jxx": 2.0, "jyy": 2.0, "jzz": 3.9}}
    assert yaw_gauge(ok, veh) == {} and ok["inertia_error"]["jzz"] == 3.9
    bad = {"inertia_error": {"jxx": 2.0, "jyy": 1.0, "jzz": 6.0}}
    y = yaw_gauge(bad, veh)
    assert bad["inertia_error"]["jzz"] == pytest.approx(0.8 * 3.0)
    assert y["torque_scale"] == pytest.approx(2.4 / 6.0)
    assert y["jzz_fitted_kgm2"] == 6.0


@pytest.mark.slow
def test_a_weaker_torque_coefficient_is_not_taken_for_yaw_inertia(tmp_path):
    """The simulator flies a Crazyflie whose rotors drag half the file's reaction torque per thrust (other
    propellers).  Calibrated with the file's torque curves, the yaw fit reads torque / jzz as a larger jzz (1.32x
    the file's when written: this closed loop's yaw identification takes only part of the factor 2, noted in
    EXPERIMENTS), above jxx + jyy (1.0x each), which no rigid body has: the calibration holds jzz at the file's
    share of jxx + jyy (the truth within 5 %) and scales the written torque curves by held / fitted, which flies
    the same yaw.  The file's own flights keep their jzz and torque (no gauge taken)."""
    from sim.diagnosis.calibrate import calibrate, calibrated_vehicle
    d = read_vehicle_yaml(CF)
    for r in d["rotors"]:
        r["torque_nm"] = [0.5 * c for c in r["torque_nm"]]
    true = tmp_path / "half_torque.yaml"
    true.write_text(yaml.safe_dump(d, sort_keys=False))
    recs = _fly_crazyflie(true, (1, 2))
    effects = ("motor_gain_mismatch", "inertia_error")
    cal = calibrate(recs[:1], CF, validate=recs[1:], effects=effects)
    J = cal.values["inertia_error"]
    assert cal.yaw, "the fitted jzz should break the rigid body's bound"
    assert cal.yaw["jzz_fitted_kgm2"] > J["jxx"] + J["jyy"]
    assert J["jzz"] == pytest.approx(J_FOERSTER[2], rel=0.05)
    assert cal.yaw["torque_scale"] == pytest.approx(J["jzz"] / cal.yaw["jzz_fitted_kgm2"])
    assert cal.yaw["torque_scale"] < 0.9
    out = tmp_path / "cal.yaml"
    calibrated_vehicle(cal, CF, out)
    written, file = read_vehicle_yaml(out), read_vehicle_yaml(CF)
    d1 = cal.values["motor_gain_mismatch"]["d1"]
    assert written["rotors"][0]["torque_nm"][1] == pytest.approx(
        file["rotors"][0]["torque_nm"][1] * (1.0 + d1) * cal.yaw["torque_scale"], rel=1e-9)
    assert written["jzz_kgm2"] == pytest.approx(J["jzz"], rel=1e-9)
    clean = calibrate(_fly_crazyflie(CF, (1,)), CF, validate=_fly_crazyflie(CF, (2,)), effects=effects)
    assert clean.yaw == {}
    assert clean.values["inertia_error"]["jzz"] == pytest.approx(J_FOERSTER[2], rel=0.05)
