"""The diagnosis' model is the simulator's model: formulas, motor lag, kernels, attitude (sim/diagnosis)."""
import numpy as np
import pytest

from sim import layout as L
from sim.config import load_sim_config
from sim.diagnosis.attitude import body_rates, rotmat
from sim.diagnosis.canonical import apply_effects, config_patch
from sim.diagnosis.effects import EFFECT_NAMES, Vocabulary
from sim.diagnosis.kernels import apply_kernel, matched_kernel, sg_kernel
from sim.diagnosis.model import ground_effect_factor, rigid_body, rotor_loads
from sim.diagnosis.motors import motor_states
from sim.dynamics import battery_voltage, derivatives
from sim.rotation import quat_from_euler, rotmat_from_euler, rotmat_from_quat
from sim.vehicle import vehicle_params

ALL_PHYSICS = {
    "ground_effect": {"radius_m": 0.21},
    "body_drag": {"kxy": 0.4, "kz": 0.6},
    "mass_error": {"mass_kg": 1.57},
    "motor_gain_mismatch": {"d1": 0.03, "d2": -0.05, "d3": -0.07, "d4": 0.02},
    "motor_lag_mismatch": {"omega1": 12.0, "omega2": 15.0, "omega3": 9.0, "omega4": 18.0},
    "battery_sag": {"exponent": 1.7},
    "cg_offset": {"dx_m": 0.007, "dy_m": -0.004},
    "inertia_error": {"jxx": 0.036, "jyy": 0.041, "jzz": 0.052},
    "idle_offset": {"idle": 0.052},
}


def _states(p, n, rng):
    X = np.zeros((n, L.NX))
    X[:, L.Z] = rng.uniform(0.02, 1.5, n)
    X[:, L.VX:L.VZ + 1] = rng.normal(0, 0.5, (n, 3))
    for k in range(n):
        X[k, L.Q0:L.Q3 + 1] = quat_from_euler(*rng.normal(0, 0.15, 3))
    X[:, L.P:L.R + 1] = rng.normal(0, 0.6, (n, 3))
    X[:, L.V1:L.V1 + 4] = rng.uniform(0.0, 0.05, (n, 4))
    X[:, L.E] = rng.uniform(0, 0.8, n) * p[L.E_CAP]
    return X


def test_specific_force_and_angular_acceleration_match_sim_dynamics():
    cfg = load_sim_config()
    sim = apply_effects(cfg, ALL_PHYSICS)
    p = vehicle_params(sim)
    rng = np.random.default_rng(7)
    n = 200
    X = _states(p, n, rng)
    f_ext = np.array([0.3, -0.2, 0.0])
    u = np.full(4, 0.075)
    f_sim, wd_sim = np.zeros((n, 3)), np.zeros((n, 3))
    for k in range(n):
        xd = np.empty(L.NX)
        derivatives(X[k], u, f_ext, p, xd)
        R = rotmat_from_quat(*X[k, L.Q0:L.Q3 + 1])
        f_sim[k] = R.T @ (xd[L.VX:L.VZ + 1] + np.array([0.0, 0.0, p[L.G]]))
        wd_sim[k] = xd[L.P:L.R + 1]
    V = np.array([battery_voltage(e, p) for e in X[:, L.E]])
    v = cfg.vehicle
    d = np.array([ALL_PHYSICS["motor_gain_mismatch"][f"d{i}"] for i in range(1, 5)])
    bat = (V / cfg.battery.v_reference_v) ** ALL_PHYSICS["battery_sag"]["exponent"]
    ge = ground_effect_factor(X[:, L.Z], ALL_PHYSICS["ground_effect"]["radius_m"], v.rotor_plane_height_m)
    af = v.airframe
    F, tau = rotor_loads(af.thrust(X[:, L.V1:L.V1 + 4]), af.torque(X[:, L.V1:L.V1 + 4]), 1.0 + d, bat, ge)
    R = np.array([rotmat_from_quat(*x[L.Q0:L.Q3 + 1]) for x in X])
    J = [ALL_PHYSICS["inertia_error"][a] for a in ("jxx", "jyy", "jzz")]
    f, wd = rigid_body(F, tau, R, X[:, L.VX:L.VZ + 1], X[:, L.P:L.R + 1], ALL_PHYSICS["mass_error"]["mass_kg"], J,
                       af, (0.007, -0.004), (0.4, 0.6), (0.3, -0.2))
    np.testing.assert_allclose(f, f_sim, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(wd, wd_sim, rtol=1e-10, atol=1e-10)


def test_motor_lag_reconstruction_is_the_simulators():
    """v_k+1 = a v_k + (1 - a) c_k with a = exp(-omega dt) against the RK4 motor state of sim.dynamics."""
    cfg = load_sim_config()
    sim = apply_effects(cfg, {"motor_lag_mismatch": ALL_PHYSICS["motor_lag_mismatch"], "idle_offset": {"idle": 0.052}})
    p = vehicle_params(sim)
    rng = np.random.default_rng(3)
    U = np.clip(0.075 + np.cumsum(rng.normal(0, 0.001, (2000, 4)), axis=0), 0.045, 0.105)
    x = np.zeros(L.NX)
    x[L.Z] = 1.0
    x[L.Q0] = 1.0
    from sim.dynamics import simulate
    traj = simulate(x.copy(), U, np.zeros(3), p, 0.005, L.RK4)
    for i in range(4):
        # the row logged before the first command holds the idle duty: the motor starts from rest
        v = motor_states(np.concatenate([[0.05], U[:, i]]), [(0, 2001)], p[L.ROT_W + i], 0.052, 0.05, 0.1, 0.005)
        # the state at row k+1 follows the command held over row k
        np.testing.assert_allclose(v[1:], traj[:2000, L.V1 + i], atol=1e-7)


def test_matched_kernel_turns_a_derivative_filter_into_a_smoother():
    """SG derivative of x on a coarse grid == matched kernel applied to x' on the fine grid."""
    dtc, dtf = 0.01, 0.005
    t = np.arange(0, 10, dtf)
    fs, ph = [0.2, 0.7, 1.6, 3.1], [0.3, 1.1, 2.0, 4.0]
    x = sum(np.sin(2 * np.pi * f * t + q) for f, q in zip(fs, ph))
    x1 = sum(2 * np.pi * f * np.cos(2 * np.pi * f * t + q) for f, q in zip(fs, ph))
    x2 = sum(-(2 * np.pi * f) ** 2 * np.sin(2 * np.pi * f * t + q) for f, q in zip(fs, ph))
    for deriv, xd in ((1, x1), (2, x2)):
        h = sg_kernel(31, deriv, dtc)
        w = matched_kernel(h, deriv, dtc, dtf)
        a = apply_kernel(x[::2], h)[40:-40]
        b = apply_kernel(xd, w)[::2][40:-40]
        assert np.max(np.abs(a - b)) < 2e-3 * np.max(np.abs(a))
        assert abs(w.sum() - 1.0) < 1e-9


def test_attitude_helpers_match_sim_rotation():
    rng = np.random.default_rng(1)
    ang = rng.normal(0, 0.4, (50, 3))
    R = rotmat(ang[:, 0], ang[:, 1], ang[:, 2])
    for k in range(50):
        np.testing.assert_allclose(R[k], rotmat_from_euler(*ang[k]), atol=1e-12)
    # body rates: inverse of model.md's Euler kinematics
    w = rng.normal(0, 0.5, (50, 3))
    phi, th = ang[:, 0], ang[:, 1]
    dphi = w[:, 0] + (w[:, 1] * np.sin(phi) + w[:, 2] * np.cos(phi)) * np.tan(th)
    dth = w[:, 1] * np.cos(phi) - w[:, 2] * np.sin(phi)
    dpsi = (w[:, 1] * np.sin(phi) + w[:, 2] * np.cos(phi)) / np.cos(th)
    np.testing.assert_allclose(body_rates(ang, np.column_stack([dphi, dth, dpsi])), w, atol=1e-12)


def test_vocabulary_is_diagnosis_md():
    vb = Vocabulary(load_sim_config())
    assert tuple(vb.effects) == EFFECT_NAMES and len(EFFECT_NAMES) == 14
    names = {e: [q.name for q in vb[e].params] for e in EFFECT_NAMES}
    assert names == {"ground_effect": ["radius_m"], "body_drag": ["kxy", "kz"], "wind": ["fx", "fy"],
                     "mass_error": ["mass_kg"], "motor_gain_mismatch": ["d1", "d2", "d3", "d4"],
                     "motor_lag_mismatch": ["omega1", "omega2", "omega3", "omega4"], "battery_sag": ["exponent"],
                     "cg_offset": ["dx_m", "dy_m"], "inertia_error": ["jxx", "jyy", "jzz"], "idle_offset": ["idle"],
                     "mocap_latency": ["delay_s"], "mocap_height_scale": ["scale", "offset_m"],
                     "gyro_bias": ["bx", "by", "bz"], "accel_bias": ["bx", "by", "bz"]}
    # nominal values are the real vehicle's (the total delay, the true mass), not differences
    assert vb.get(vb.nominal, "mocap_latency") == {"delay_s": pytest.approx(0.010)}
    assert vb.get(vb.nominal, "mass_error") == {"mass_kg": pytest.approx(1.4)}


def test_config_patch_switches_every_effect_on():
    cfg = load_sim_config()
    effects = dict(ALL_PHYSICS, wind={"fx": 0.1, "fy": 0.2}, mocap_latency={"delay_s": 0.03},
                   mocap_height_scale={"scale": 1.2, "offset_m": 0.1}, gyro_bias={"bx": 0.01, "by": 0.0, "bz": 0.0},
                   accel_bias={"bx": 0.1, "by": 0.0, "bz": 0.0})
    assert set(effects) == set(EFFECT_NAMES)
    sim = apply_effects(cfg, effects)
    env = sim.environment
    assert env.ground_effect.enabled and env.ground_effect.radius_m == 0.21
    assert env.motor_gain_mismatch.d == [0.03, -0.05, -0.07, 0.02]
    assert sim.sensors.mocap.latency_s == 0.03 and sim.sensors.mocap.height_scale == 1.2
    assert sim.sensors.imu.gyro_bias_rad_s[0] == 0.01 and env.wind.fx_n == 0.1
    assert "environment" in config_patch({"wind": {"fx": 0.0, "fy": 0.0}}, cfg)


# ---------------------------------------------------------------------------- the speed-ups keep every bit
def test_savgol_and_first_order_filter_are_scipys_bit_for_bit():
    """kernels.py's own Savitzky-Golay weights and first-order filter (scipy.signal's import is not paid) give
    scipy's numbers exactly, for the windows, orders, steps and lags the diagnosis uses and around them."""
    from scipy.signal import lfilter, savgol_coeffs

    from sim.diagnosis.kernels import first_order_filter, savgol_dot

    for w in (4, 5, 7, 9, 11, 21, 31, 41):
        for order in range(0, 4):
            for deriv in range(0, 3):
                for dt in (0.005, 0.01, 1 / 120):
                    if order < w:
                        assert np.array_equal(savgol_coeffs(w, order, deriv=deriv, delta=dt, use="dot"),
                                              savgol_dot(w, order, deriv, dt)), (w, order, deriv, dt)
    rng = np.random.default_rng(7)
    for _ in range(50):
        x = np.clip(rng.normal(3e4, 1e4, size=int(rng.integers(5, 2000))), 0, None)
        a = float(np.exp(-rng.uniform(5, 60) * 0.01))
        want, _ = lfilter([0.0, 1 - a], [1.0, -a], x, zi=[x[0]])
        assert np.array_equal(want, first_order_filter(0.0, 1 - a, -a, x, x[0]))
        want, _ = lfilter([1 - a], [1.0, -a], x, zi=[a * x[0]])        # b of one tap, as discovery's low-pass
        assert np.array_equal(want, first_order_filter(1 - a, 0.0, -a, x, a * x[0]))


def _rigid_body_numpy(F, tau, R, vel, w, mass, J, af, cg, drag, wind, vz_scale, h, aero):
    """model.rigid_body as numpy array expressions (the code the compiled rows replaced, kept as the reference)."""
    from sim.diagnosis.attitude import world_to_body
    T = F.sum(axis=1)
    (kxy, kz), (fx, fy), (dx, dy), (jx, jy, jz) = drag, wind, cg, J
    f = world_to_body(R, np.column_stack([fx - kxy * vel[:, 0], fy - kxy * vel[:, 1], -kz * vel[:, 2] / vz_scale])) / mass
    f[:, 2] += T / mass
    x, y = af.position_m[:, 0], af.position_m[:, 1]
    Mx, My, Mz = (F * y).sum(axis=1) - dy * T, -(F * x).sum(axis=1) + dx * T, -(tau * af.spin).sum(axis=1)
    FdB = world_to_body(R, np.column_stack([-kxy * vel[:, 0], -kxy * vel[:, 1], -kz * vel[:, 2] / vz_scale]))
    Mx, My = Mx - h * FdB[:, 1], My + h * FdB[:, 0]
    rate_damp, flap_damp, tv_drag, vel_drag_b = aero
    M = (rate_damp[None, :] + flap_damp[None, :] * T[:, None]) * w
    Mx, My, Mz = Mx + M[:, 0], My + M[:, 1], Mz + M[:, 2]
    vb = world_to_body(R, vel / np.array([1.0, 1.0, vz_scale]))
    f = f + (tv_drag[None, :] * T[:, None] + vel_drag_b[None, :]) * vb / mass
    wd = np.column_stack([Mx / jx + w[:, 1] * w[:, 2] * (jy - jz) / jx, My / jy + w[:, 0] * w[:, 2] * (jz - jx) / jy,
                          Mz / jz + w[:, 0] * w[:, 1] * (jx - jy) / jz])
    return f, wd


def test_the_compiled_rows_are_the_array_expressions_bit_for_bit():
    """model.rigid_body and rotor_loads run compiled row by row (a fit evaluates them some 25,000 times per
    flight); each sum and product keeps numpy's order, so a diagnosis gives the same numbers to the bit as the
    array code did: checked against that code (above) on random rows, every term on and off."""
    from sim.config import CONFIG_DIR
    from sim.diagnosis.model import rigid_body, rotor_loads
    from sim.diagnosis.pipeline import load_vehicle_config

    rng = np.random.default_rng(3)
    for cfg in (load_sim_config(), load_vehicle_config(str(CONFIG_DIR / "vehicle" / "crazyflie21.yaml"))):
        af, n = cfg.vehicle.airframe, 997
        N = af.n
        F0, tau0 = rng.uniform(0.05, 3.0, (n, N)), rng.uniform(1e-4, 2e-2, (n, N))
        gain, bat, ge = rng.uniform(0.7, 1.3, N), rng.uniform(0.8, 1.1, n), rng.uniform(1.0, 1.4, n)
        F, tau = rotor_loads(F0, tau0, gain, bat, ge)
        assert np.array_equal(F, F0 * gain * (bat * ge)[:, None]) and np.array_equal(tau, tau0 * gain * bat[:, None])
        ang = rng.normal(0, 0.4, (n, 3))
        R = rotmat(ang[:, 0], ang[:, 1], ang[:, 2])
        vel, w = rng.normal(0, 1.5, (n, 3)), rng.normal(0, 2.0, (n, 3))
        J = tuple(rng.uniform(1e-5, 5e-2, 3))
        for case in range(16):
            drag = tuple(rng.uniform(0.0, 0.5, 2)) if case & 1 else (0.0, 0.0)
            wind = tuple(rng.normal(0.0, 0.2, 2)) if case & 2 else (0.0, 0.0)
            h = float(rng.uniform(-0.05, 0.05)) if case & 4 else 0.0
            aero = tuple(rng.normal(0.0, s, 3) for s in (1e-3, 1e-2, 1e-2, 1e-2)) if case & 8 else (np.zeros(3),) * 4
            args = (F, tau, R, vel, w, float(rng.uniform(0.02, 1.5)), J, af, tuple(rng.normal(0, 0.01, 2)), drag, wind,
                    float(rng.uniform(0.9, 1.1)))
            got = rigid_body(*args, drag_height_m=h, aero=aero if case & 8 else None)
            want = _rigid_body_numpy(*args, h, aero)
            for g, x in zip(got, want):
                assert np.array_equal(g, x), (case, np.max(np.abs(g - x)))


def test_correlate_at_is_scipys_correlate1d_bit_for_bit():
    """kernels.correlate_at (a motor state smoothed at the comparison rows only) gives scipy.ndimage's numbers
    exactly: symmetric, antisymmetric and general kernels of odd and even length, rows at the edges included."""
    from scipy.ndimage import correlate1d

    from sim.diagnosis.kernels import correlate_at

    rng = np.random.default_rng(11)
    for trial in range(600):
        m, n = int(rng.integers(1, 400)), int(rng.integers(1, 80))
        x = rng.normal(size=m) * 10 ** rng.uniform(-3, 5)
        w = rng.normal(size=n)
        if trial % 3 == 1:
            w = (w + w[::-1]) / 2
        elif trial % 3 == 2:
            w = (w - w[::-1]) / 2
        rows = np.sort(rng.choice(m, size=int(rng.integers(0, m + 1)), replace=False))
        assert np.array_equal(correlate_at(x, w, rows), correlate1d(x, w, mode="constant", cval=0.0)[rows]), trial


def test_quantities_skipping_nominal_effects_is_applying_them_all():
    """Vocabulary.quantities leaves out effects at their nominal parameters (no-ops by construction): the
    quantities are bit for bit those of applying every effect, for any mix of moved and nominal effects."""
    from sim.config import CONFIG_DIR
    from sim.diagnosis.pipeline import load_vehicle_config

    rng = np.random.default_rng(5)
    for cfg in (load_sim_config(), load_vehicle_config(str(CONFIG_DIR / "vehicle" / "crazyflie21.yaml"))):
        vb = Vocabulary(cfg)
        assert vb._skippable            # the registry's effects are no-ops at nominal and write apart
        for _ in range(30):
            th = vb.nominal.copy()
            for name in rng.choice(list(vb.effects), size=int(rng.integers(0, 4)), replace=False):
                sl = vb.slices[name]
                th[sl] = rng.uniform(vb.lo[sl], vb.hi[sl])
            q = vb.quantities(th)
            full = vb._q0.copy()
            for name, e in vb.effects.items():
                vb._apply(e, th[vb.slices[name]], full)
            for k in q.__slots__:
                assert np.array_equal(np.asarray(getattr(q, k), float), np.asarray(getattr(full, k), float)), k
