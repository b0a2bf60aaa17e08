"""Discovery (sim/diagnosis/discovery.py, features.py): physics the vocabulary lacks, named, modelled, flown.

The open-world flights (configs/diagnosis/generator.yaml `open_world`) carry physics the vocabulary has no word
for, flown by the simulator's own models, which are not the discovery stage's features: rotor-flapping damping
-k T omega (fitted as moments per rate, or per rate x thrust), each rotor's H-force at its hub (fitted as thrust x
body velocity), a discrete IIR filter on the IMU (fitted as a lag operator, then a first-order low-pass), a rotor
whose gain switches (fitted as per-window thrust loss).  Each must be named with the right sign, its size within
30 %, the right rotor, and nothing else blamed; clean flights of other missions, seeds and noise levels must give
no discovered term.
"""
import json

import numpy as np
import pytest

from sim import layout as L
from sim.config import ConfigError, apply_overrides, load_sim_config
from sim.diagnosis import diagnose, render_report
from sim.diagnosis.features import READINGS, reading_of
from sim.diagnosis.generate import clean_variety_cases, load_generator_config, open_world_cases
from sim.diagnosis.model import rigid_body
from sim.dynamics import derivatives
from sim.rotation import rotmat_from_quat
from sim.vehicle import vehicle_params

TRUTH = {c.name: c.truth for c in load_generator_config().open_world}
KINDS = {"term", "transient", "sensor_lag"}


# ------------------------------------------------------------------------------------------ physics (fast)
def _hover_state(p, rates=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), v_motor=0.04):
    x = np.zeros(L.NX)
    x[L.Z] = 1.0
    x[L.Q0] = 1.0
    x[L.VX:L.VZ + 1] = vel
    x[L.P:L.R + 1] = rates
    x[L.V1:L.V1 + 4] = v_motor
    return x


def _xd(cfg, x):
    p = vehicle_params(cfg)
    xd = np.zeros(L.NX)
    derivatives(x, np.full(4, 0.05 + x[L.V1]), np.zeros(3), p, xd)
    return xd, p


def _thrust(cfg, x) -> float:
    af = cfg.vehicle.airframe
    return float(af.thrust(x[None, L.V1:L.V1 + 4]).sum())


def test_flap_damping_is_minus_k_thrust_rate():
    """environment.aero: the moment -k_a T omega_a on each axis (sim/dynamics.py), by hand."""
    base = load_sim_config()
    k = [0.006, 0.005, 0.003]
    cfg = apply_overrides(base, {"environment": {"aero": {"flap_damping_nms_per_rad_per_n": k}}}, "test")
    x = _hover_state(vehicle_params(cfg), rates=(0.4, -0.3, 0.2))
    xd0, _ = _xd(base, x)
    xd1, p = _xd(cfg, x)
    T = _thrust(cfg, x)
    J = (p[L.JXX], p[L.JYY], p[L.JZZ])
    for i, w in enumerate((0.4, -0.3, 0.2)):
        assert xd1[L.P + i] - xd0[L.P + i] == pytest.approx(-k[i] * T * w / J[i], rel=1e-9)


def test_hub_drag_is_minus_k_thrust_hub_velocity():
    """Level, no rotation: each rotor's H-force -k F_i v_B sums to -k T v (the hubs move with the body)."""
    base = load_sim_config()
    cfg = apply_overrides(base, {"environment": {"aero": {"hub_drag_per_m_s": 0.02}}}, "test")
    x = _hover_state(vehicle_params(cfg), vel=(0.5, -0.2, 0.3))
    xd0, _ = _xd(base, x)
    xd1, p = _xd(cfg, x)
    T = _thrust(cfg, x)
    assert xd1[L.VX] - xd0[L.VX] == pytest.approx(-0.02 * T * 0.5 / p[L.MASS], rel=1e-9)
    assert xd1[L.VY] - xd0[L.VY] == pytest.approx(-0.02 * T * -0.2 / p[L.MASS], rel=1e-9)
    assert xd1[L.VZ] == pytest.approx(xd0[L.VZ], abs=1e-12)       # in the rotor plane only


def test_imu_lowpass_step_response():
    """sensors.imu.gyro_lowpass_s: y_k = y_k-1 + a (x_k - y_k-1), a = 1 - exp(-dt / tau), from the first sample."""
    from sim import sensors as S

    cfg = load_sim_config()
    cfg = apply_overrides(cfg, {"sensors": {"noise": False, "imu": {"gyro_lowpass_s": 0.02}}}, "test")
    p, sp = vehicle_params(cfg), S.sensor_params(cfg)
    hist = np.zeros((S.history_length(sp), 6))
    ss = np.zeros(S.NSS)
    y = np.zeros(S.NY)
    x = _hover_state(p)
    R = np.eye(3)
    S.measure(x, np.zeros(L.NX), R, 0.0, 0.0, 0.0, p, sp, hist, ss, np.zeros(S.NNOISE), y)
    assert y[S.GYRO_X] == pytest.approx(0.0, abs=1e-3)
    x[L.P] = 0.5                                   # a step in the roll rate
    S.measure(x, np.zeros(L.NX), R, 0.0, 0.0, 0.0, p, sp, hist, ss, np.zeros(S.NNOISE), y)
    a = 1.0 - np.exp(-cfg.settings.dt_s / 0.02)
    assert y[S.GYRO_X] == pytest.approx(a * 0.5, abs=cfg.sensors.imu.gyro_lsb_rad_s)


def test_discovered_terms_of_the_vehicle_file_are_flown_and_modelled():
    """sim/effects/discovered.py: the same terms in sim.dynamics and in the diagnosis' rigid body (to 1e-10)."""
    base = load_sim_config()
    terms = [{"signal": "ang_acc_x", "feature": "rate_x", "coefficient": -2.5},
             {"signal": "ang_acc_y", "feature": "rate_y*thrust_total", "coefficient": -0.2},
             {"signal": "acc_x", "feature": "thrust_total*vel_bx", "coefficient": -0.016},
             {"signal": "acc_y", "feature": "vel_by", "coefficient": -0.3}]
    cfg = apply_overrides(base, {"vehicle": {"discovered": terms}}, "test")
    p = vehicle_params(cfg)
    v = cfg.vehicle
    assert p[L.RATE_DAMP] == pytest.approx(-2.5 * v.jxx_kgm2)
    assert p[L.FLAP_DAMP + 1] == pytest.approx(-0.2 * v.jyy_kgm2)
    assert p[L.TV_DRAG] == pytest.approx(-0.016 * v.mass_kg)
    # a tilted, moving, rotating state: the simulator's derivatives against the diagnosis' rigid body
    x = _hover_state(p, rates=(0.3, -0.2, 0.1), vel=(0.4, 0.3, -0.1))
    q = np.array([0.99, 0.08, -0.05, 0.03])
    x[L.Q0:L.Q3 + 1] = q / np.linalg.norm(q)
    xd = np.zeros(L.NX)
    derivatives(x, np.full(4, 0.09), np.zeros(3), p, xd)
    from sim.effects import Quantities
    qq = Quantities.nominal(cfg)
    af = v.airframe
    Rm = rotmat_from_quat(*x[L.Q0:L.Q3 + 1])
    F, tau = af.thrust(x[None, L.V1:L.V1 + 4]), af.torque(x[None, L.V1:L.V1 + 4])
    f, wd = rigid_body(F, tau, Rm[None], x[None, L.VX:L.VZ + 1], x[None, L.P:L.R + 1], v.mass_kg, qq.inertia_kgm2, af,
                       (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), 1.0, aero=(qq.rate_damp, qq.flap_damp, qq.tv_drag, qq.vel_drag_b))
    f_sim = Rm.T @ (xd[L.VX:L.VZ + 1] + np.array([0.0, 0.0, v.gravity_m_s2]))
    np.testing.assert_allclose(f[0], f_sim, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(wd[0], xd[L.P:L.R + 1], rtol=1e-10, atol=1e-10)


def test_a_term_the_simulator_cannot_fly_is_refused_naming_the_field(tmp_path):
    import yaml
    from sim.config import CONFIG_DIR, read_vehicle_yaml
    data = read_vehicle_yaml(CONFIG_DIR / "vehicle" / "qball_x4.yaml")
    data["discovered"] = [{"signal": "ang_acc_x", "feature": "rate_y", "coefficient": -1.0}]
    for k in ("battery_file", "sensors_file", "gains_file"):
        if data.get(k):
            data[k] = str((CONFIG_DIR / "vehicle" / data[k]).resolve())
    path = tmp_path / "v.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as e:
        load_sim_config(vehicle=path)
    assert "discovered" in str(e.value) and "no simulator model" in str(e.value)


def test_readings_carry_the_physical_sign():
    """A damping moment or a drag force opposes its feature: only negative coefficients are plausible."""
    for f, s in (("rate_x", "ang_acc_x"), ("rate_z*thrust_total", "ang_acc_z"), ("thrust_total*vel_by", "acc_y"),
                 ("vel_bx", "acc_x")):
        rd = reading_of(f, s)
        assert rd is not None and rd.plausible[1] < 0 and not rd.vocabulary
    assert reading_of("rate_y", "ang_acc_x") is None          # a cross-axis rate has no reading
    assert reading_of("thrust_3", "ang_acc_x").vocabulary     # a rotor's thrust is the vocabulary's
    assert all(r.words and r.unit for r in READINGS.values())


# ------------------------------------------------------------------------------------------ proof (slow)
@pytest.fixture(scope="module")
def results():
    out = {}
    for c in open_world_cases(0, names=[n for n in TRUTH if n not in ("reaction_torque_low_rotor1", "stale_imu_rows")]):
        out[c.name] = (diagnose(c.recording.without_truth(), name=c.name), c)
    return out


def _entries(res, kind=None):
    return [e for e in res["discovered"] if kind is None or e["kind"] == kind]


def _hover_value(term) -> float:
    """A damping term's moment per rate at hover thrust (N m s/rad), whichever form was chosen."""
    ph = term["physical"]
    return ph.get("at_hover", ph["value"])


def _assert_damping(res, truth):
    terms = {e["signal"]: e["terms"] for e in _entries(res, "term") if e["signal"].startswith("ang_acc_")}
    for i, a in enumerate("xyz"):
        sig = f"ang_acc_{a}"
        assert sig in terms, (sig, res["discovered"])
        ts = [t for t in terms[sig] if t["feature"] in (f"rate_{a}", f"rate_{a}*thrust_total")]
        assert len(ts) == 1, terms[sig]
        k = _hover_value(ts[0])
        assert k < 0 and abs(-k - truth[i]) <= 0.3 * truth[i], (sig, k, truth[i])


@pytest.mark.slow
def test_rate_damping_is_named_not_inertia(results):
    res, _ = results["rate_damping"]
    _assert_damping(res, TRUTH["rate_damping"]["rate_damping_nms_per_rad"])
    assert not res["findings"]                                  # never "inertia +65 %"
    assert {e["kind"] for e in res["discovered"]} == {"term"}
    assert res["verdict"] == "explained"
    for e in _entries(res):
        assert e["held_out"]["rmse_after"] < 0.3 * e["held_out"]["rmse_before"]
    # flown by the simulator, the discovered terms make the open-loop replays fit
    rep = res["discovery"]["replay"]
    assert rep["after"]["attitude_rmse_deg"] < 0.3 * rep["before"]["attitude_rmse_deg"]


@pytest.mark.slow
def test_rate_damping_beside_a_vocabulary_effect(results):
    res, _ = results["rate_damping_and_gain"]
    _assert_damping(res, TRUTH["rate_damping_and_gain"]["rate_damping_nms_per_rad"])
    assert [f["effect"] for f in res["findings"]] == ["motor_gain_mismatch"]
    assert res["findings"][0]["parameters"]["d3"] == pytest.approx(-0.07, abs=0.015)


@pytest.mark.slow
def test_imu_lowpass_is_named_per_sensor(results):
    res, _ = results["imu_lowpass"]
    lags = {e["sensor"]: e for e in _entries(res, "sensor_lag")}
    truth = TRUTH["imu_lowpass"]
    assert lags["gyro"]["lag_s"] == pytest.approx(truth["gyro_lag_s"], rel=0.3)
    assert lags["accel"]["lag_s"] == pytest.approx(truth["accel_lag_s"], rel=0.3)
    # the motion capture against the commands: its configured latency (the IMU lag does not move it)
    lat = load_sim_config().sensors.mocap.latency_s
    assert lags["mocap"]["lag_s"] == pytest.approx(lat, rel=0.5)
    assert lags["mocap"]["lag_vs_gyro_s"] < lags["mocap"]["lag_s"]
    # nothing else blamed: no motor lag, no inertia, no latency of its own, no term
    assert not res["findings"] and not _entries(res, "term") and not _entries(res, "transient")
    assert {s["effect"] for s in res["discovery"]["superseded"]} >= {"motor_lag_mismatch", "mocap_latency"}


@pytest.mark.slow
@pytest.mark.parametrize("name", ["intermittent_rotor3", "intermittent_rotor2"])
def test_intermittent_thrust_loss_is_a_transient_of_the_right_rotor(results, name):
    res, _ = results[name]
    spec = next(s for s in load_generator_config().open_world if s.name == name)
    fault = spec.rotor_fault
    tr = _entries(res, "transient")
    assert len(tr) == 1, res["discovered"]
    t = tr[0]
    assert t["rotor"] == fault["rotor"]
    assert t["loss"] == pytest.approx(1.0 - fault["gain"], rel=0.3)
    assert t["length_s"] == pytest.approx(fault["length_s"], rel=0.3)
    assert t["every_s"] == pytest.approx(fault["every_s"], rel=0.3)
    # every window is a real fault window (the schedule: the first length_s of every every_s)
    for a, b in t["windows"]:
        phase = a % fault["every_s"]
        assert phase < fault["length_s"] + 0.1 or phase > fault["every_s"] - 0.1, (a, b)
    # the averaged constant gain is not the headline, and nothing else is blamed
    assert "motor_gain_mismatch" not in [f["effect"] for f in res["findings"]]
    assert not _entries(res, "term") and not _entries(res, "sensor_lag")


@pytest.mark.slow
def test_rotor_drag_is_named_not_body_drag(results):
    res, _ = results["rotor_drag"]
    k = TRUTH["rotor_drag"]["rotor_drag_per_m_s"]
    terms = {e["signal"]: e["terms"] for e in _entries(res, "term")}
    for a in "xy":
        ts = [t for t in terms[f"acc_{a}"] if t["feature"] == f"thrust_total*vel_b{a}"]
        assert len(ts) == 1 and ts[0]["physical"]["value"] == pytest.approx(-k, rel=0.3)
    assert set(terms) <= {"acc_x", "acc_y"}
    assert "body_drag" not in [f["effect"] for f in res["findings"]]
    assert "body_drag" in [s["effect"] for s in res["discovery"]["superseded"]]


@pytest.mark.slow
def test_json_contract_and_report(results):
    res, case = results["rate_damping_and_gain"]
    json.dumps(res)
    all_entries = [e for r, _ in results.values() for e in r["discovered"]]
    assert {e["kind"] for e in all_entries} == KINDS
    for r, _ in results.values():
        for e in r["discovered"]:
            assert e["kind"] in KINDS and e["signal"] in r["nominal"]["by_signal"]
            assert isinstance(e["physics"], str) and e["physics"]
            assert set(e["held_out"]) >= {"rmse_before", "rmse_after"}
            for t in e["terms"]:
                assert set(t) >= {"feature", "coefficient", "std"}
            if e["kind"] == "transient":
                assert isinstance(e["rotor"], int) and all(len(w) == 2 and w[0] < w[1] for w in e["windows"])
            if e["kind"] == "sensor_lag":
                assert e["sensor"] in ("gyro", "accel", "mocap") and isinstance(e["lag_s"], float)
    page = render_report(res, case.recording.without_truth())
    assert "Discovered: physics the vocabulary lacks" in page and page.count("<img") >= 4
    assert "rotor flapping" in page


@pytest.mark.slow
def test_clean_flights_give_no_discovered_term():
    """20 clean flights: four missions, three noise levels, twenty seeds."""
    cases = clean_variety_cases(0)
    assert len(cases) == 20 and len({c.variant["mission"] for c in cases}) == 4
    for c in cases:
        res = diagnose(c.recording.without_truth(), name=c.name)
        assert res["discovered"] == [], (c.name, res["discovered"])
        assert not res["discovery"]["superseded"] and not res["discovery"]["unnamed"], c.name


@pytest.mark.slow
def test_calibrate_writes_the_terms_and_the_vehicle_flies_them(tmp_path):
    """qball calibrate on two flights of a vehicle with rate damping writes the discovered terms into the vehicle
    file; the simulator flies them (qball sim --vehicle), and a third flight diagnosed against that file has no
    damping left to discover."""
    from backend.cli import main
    from sim.config import CONFIG_DIR
    from sim.control.gains import gains_for
    from sim.diagnosis.generate import fly
    from sim.recording import write_recording

    gc = load_generator_config()
    spec = next(s for s in gc.open_world if s.name == "rate_damping")
    base = load_sim_config()
    sim = apply_overrides(base, {"environment": {"aero": spec.aero}}, "test")
    gains = gains_for(base.vehicle)
    paths = []
    for s in (31, 32, 33):
        p = tmp_path / f"damped_{s}.csv"
        write_recording(p, fly(gc.mission, sim, gains, seed=s).without_truth())
        paths.append(p)
    out = tmp_path / "damped.yaml"
    code = main(["calibrate", str(paths[0]), str(paths[1]), "--vehicle", str(CONFIG_DIR / "vehicle" / "qball_x4.yaml"),
                 "--out", str(out), "--json", str(tmp_path / "cal.json"), "--quiet"])
    assert code == 0
    cal = json.loads((tmp_path / "cal.json").read_text())
    feats = {(t["signal"], t["feature"]) for t in cal["discovered"]["terms"]}
    for a in "xy":
        assert feats & {(f"ang_acc_{a}", f"rate_{a}"), (f"ang_acc_{a}", f"rate_{a}*thrust_total")}, feats
    cfg = load_sim_config(vehicle=out)
    assert cfg.vehicle.discovered
    p = vehicle_params(cfg)
    assert p[L.RATE_DAMP] + p[L.FLAP_DAMP] * 13.7 < 0 and p[L.RATE_DAMP + 1] + p[L.FLAP_DAMP + 1] * 13.7 < 0
    res = diagnose(fly(gc.mission, sim, gains, seed=33).without_truth(), cfg, name="third")
    left = [e for e in res["discovered"] if e["signal"] in ("ang_acc_x", "ang_acc_y")]
    assert not left, left
    # the calibrated vehicle's own flight (qball sim --vehicle) carries the damping: the same file, flown
    own = fly(gc.mission, cfg, gains_for(cfg.vehicle), seed=34)
    assert np.isfinite(own["true_z"]).all() and own["true_z"].max() > 0.5


def test_declared_imu_lowpass_kernel_is_the_sensors_filter():
    """model.lowpass_kernel through kernels.apply_kernel reproduces sim/sensors.py's recursion (to its 6-tau tail)."""
    from sim.diagnosis.kernels import apply_kernel
    from sim.diagnosis.model import lowpass_kernel

    dt, tau = 0.005, 0.012
    rng = np.random.default_rng(5)
    x = np.cumsum(rng.normal(0, 1, 400))
    a = 1.0 - np.exp(-dt / tau)
    y = np.empty_like(x)
    y[0] = x[0]
    for k in range(1, len(x)):
        y[k] = y[k - 1] + a * (x[k] - y[k - 1])
    w = lowpass_kernel(tau, dt)
    got = apply_kernel(x, w)
    K = len(w) // 2
    np.testing.assert_allclose(got[K:-K], y[K:-K], atol=0.01 * np.abs(x).max())
    assert lowpass_kernel(0.0, dt).tolist() == [1.0]


@pytest.mark.slow
def test_cli_discovery_switch(tmp_path, capsys):
    """qball diagnose says what it discovered; --no-discovery gives the vocabulary's answer alone."""
    from backend.cli import main
    from sim.recording import write_recording

    c = open_world_cases(0, names=["rotor_drag"])[0]
    rec = tmp_path / "rotor_drag.csv"
    write_recording(rec, c.recording.without_truth())
    assert main(["diagnose", str(rec), "--json", str(tmp_path / "on.json"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "discovered (term, acc_x)" in out and "not a finding: body_drag" in out
    assert main(["diagnose", str(rec), "--json", str(tmp_path / "off.json"), "--quiet", "--no-discovery"]) == 0
    off = json.loads((tmp_path / "off.json").read_text())
    assert off["discovered"] == [] and off["discovery"]["enabled"] is False
    assert [f["effect"] for f in off["findings"]] == ["body_drag"]
