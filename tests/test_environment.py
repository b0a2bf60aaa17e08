"""Each hidden-physics model changes the forces exactly as its canonical formula (diagnosis.md)."""
import math

import numpy as np
import pytest

from sim import layout as L
from sim.config import EnvironmentConfig
from sim.dynamics import battery_voltage, derivatives
from sim.environment import external_force, wind_params
from sim.vehicle import initial_state, vehicle_params

from conftest import hover_u

V_H = 0.0286125  # hover motor state, m g / (4 K)


def with_env(cfg, **effects):
    env = EnvironmentConfig.model_validate(effects)
    return cfg.model_copy(update={"environment": env})


def accel(p, x, u=None, f=np.zeros(3)):
    xd = np.zeros(L.NX)
    derivatives(x, np.full(4, hover_u(p)) if u is None else np.asarray(u, float), f, p, xd)
    return xd


def test_ground_effect_formula(cfg):
    p = vehicle_params(with_env(cfg, ground_effect={"enabled": True, "radius_m": 0.13}))
    x = initial_state(p, position=(0, 0, 0.2), motors=V_H)
    h = 0.2 + 0.10
    factor = 1 / (1 - (0.13 / (4 * h)) ** 2)
    assert accel(p, x)[L.VZ] == pytest.approx(9.81 * (factor - 1), rel=1e-12)
    # h is held at R/2 near the floor: factor 4/3
    p2 = vehicle_params(with_env(cfg, ground_effect={"enabled": True, "radius_m": 0.5}))
    x2 = initial_state(p2, position=(0, 0, 0.01), motors=V_H)
    assert accel(p2, x2)[L.VZ] == pytest.approx(9.81 * (4 / 3 - 1), rel=1e-12)


def test_body_drag_formula(cfg):
    p = vehicle_params(with_env(cfg, body_drag={"enabled": True, "kxy": 0.3, "kz": 0.5}))
    x = initial_state(p, position=(0, 0, 1), velocity=(1.0, -2.0, 0.5), motors=V_H)
    a = accel(p, x)
    assert a[L.VX:L.VZ + 1] == pytest.approx([-0.3 * 1 / 1.4, 0.3 * 2 / 1.4, -0.5 * 0.5 / 1.4], rel=1e-12)


def test_wind_force(cfg):
    c = with_env(cfg, wind={"enabled": True, "fx_n": 0.2, "fy_n": -0.1})
    f = np.zeros(3)
    external_force(wind_params(c), np.zeros(2), 0.0, 0.0, f)
    p = vehicle_params(c)
    a = accel(p, initial_state(p, position=(0, 0, 1), motors=V_H), f=f)
    assert a[L.VX] == pytest.approx(0.2 / 1.4) and a[L.VY] == pytest.approx(-0.1 / 1.4)


def test_wind_gusts_have_the_configured_std(cfg):
    c = with_env(cfg, wind={"enabled": True, "gust_std_n": 0.3, "gust_time_constant_s": 0.5})
    wp = wind_params(c)
    rng = np.random.default_rng(3)
    g, f = np.zeros(2), np.zeros(3)
    xs = []
    for n in rng.standard_normal((40000, 2)):
        external_force(wp, g, n[0], n[1], f)
        xs.append(f[0])
    assert np.std(xs[2000:]) == pytest.approx(0.3, rel=0.1)   # stationary Gauss-Markov std


def test_mass_error(cfg):
    p = vehicle_params(with_env(cfg, mass_error={"enabled": True, "mass_kg": 1.5}))
    a = accel(p, initial_state(p, position=(0, 0, 1), motors=V_H))
    assert a[L.VZ] == pytest.approx(4 * 120 * V_H / 1.5 - 9.81, rel=1e-12)


def test_inertia_error(cfg):
    p = vehicle_params(with_env(cfg, inertia_error={"enabled": True, "jxx": 0.04, "jyy": 0.03, "jzz": 0.04}))
    x = initial_state(p, position=(0, 0, 1), motors=V_H)
    x[L.V1 + 2] += 0.001
    assert accel(p, x)[L.P] == pytest.approx(120 * 0.2 * 0.001 / 0.04, rel=1e-12)


def test_motor_gain_mismatch(cfg):
    p = vehicle_params(with_env(cfg, motor_gain_mismatch={"enabled": True, "d": [0, 0, -0.1, 0]}))
    a = accel(p, initial_state(p, position=(0, 0, 1), motors=V_H))
    # rotor 3 gives 10 % less thrust: roll moment -0.1 K v l, yaw moment -0.1 K_yaw v
    assert a[L.P] == pytest.approx(-0.1 * 120 * V_H * 0.2 / 0.03, rel=1e-12)
    assert a[L.R] == pytest.approx(-0.1 * 4 * V_H / 0.04, rel=1e-12)


def test_motor_lag_mismatch(cfg):
    p = vehicle_params(with_env(cfg, motor_lag_mismatch={"enabled": True, "omega_rad_s": [15, 15, 10, 20]}))
    x = initial_state(p, position=(0, 0, 1))
    a = accel(p, x, u=[0.06] * 4)
    assert a[L.V1:L.V1 + 4] == pytest.approx([0.15, 0.15, 0.10, 0.20], rel=1e-12)


def test_battery_sag(cfg):
    c = with_env(cfg, battery_sag={"enabled": True, "exponent": 1.5})
    p = vehicle_params(c)
    x = initial_state(p, position=(0, 0, 1), motors=V_H)
    x[L.E] = 0.5 * p[L.E_CAP]               # half the energy drawn: V = 12.6 - 2.0 / 2 = 11.6 V
    assert battery_voltage(x[L.E], p) == pytest.approx(11.6)
    a = accel(p, x)
    assert a[L.VZ] == pytest.approx(9.81 * ((11.6 / 11.1) ** 1.5 - 1), rel=1e-12)
    # the pack drains: at hover the power is c * 4 F^1.5 + idle
    F = 120 * V_H * (11.6 / 11.1) ** 1.5
    assert a[L.E] == pytest.approx(6.1 * 4 * F ** 1.5 + 10.0, rel=1e-12)


def test_cg_offset(cfg):
    p = vehicle_params(with_env(cfg, cg_offset={"enabled": True, "dx_m": 0.01, "dy_m": -0.005}))
    a = accel(p, initial_state(p, position=(0, 0, 1), motors=V_H))
    T = 1.4 * 9.81
    assert a[L.Q] == pytest.approx(0.01 * T / 0.03, rel=1e-12)     # M = dx T
    assert a[L.P] == pytest.approx(0.005 * T / 0.03, rel=1e-12)    # L = -dy T


def test_idle_offset(cfg):
    p = vehicle_params(with_env(cfg, idle_offset={"enabled": True, "idle": 0.052}))
    a = accel(p, initial_state(p, position=(0, 0, 1)), u=[0.06] * 4)
    assert a[L.V1] == pytest.approx(15 * (0.06 - 0.052), rel=1e-12)
    a0 = accel(p, initial_state(p, position=(0, 0, 1)), u=[0.051] * 4)
    assert a0[L.V1] == 0.0     # below the idle duty no thrust builds up


def test_all_effects_off_by_default(cfg):
    from sim.vehicle import vehicle_params as vp
    p = vp(cfg)
    assert p[L.GE_RADIUS] == 0 and p[L.DRAG_XY] == 0 and p[L.BAT_EXP] == 0 and p[L.CG_DX] == 0
    assert p[L.MASS] == 1.4 and p[L.IDLE] == 0.05
