"""Physics of the 6DOF core, against hand-derived values (model.md, Table 4)."""
import math

import numpy as np
import pytest

from sim import layout as L
from sim.dynamics import derivatives, simulate, step
from sim.vehicle import initial_state

from conftest import hover_u

DT = 0.005
ZERO_F = np.zeros(3)


def run(x, u, p, seconds, method=L.RK4, dt=DT):
    U = np.tile(np.asarray(u, float), (int(round(seconds / dt)), 1))
    return simulate(x.copy(), U, ZERO_F, p, dt, method)


def test_hover_duty_is_0_0786(p):
    # model.md: hover needs u_i - 0.05 = m g / (4K) = 1.4 * 9.81 / 480 = 0.0286125
    assert hover_u(p) == pytest.approx(0.0786125, abs=1e-9)


@pytest.mark.parametrize("method", [L.EULER, L.RK4])
def test_hover_holds_altitude(p, airborne, method):
    xs = run(airborne, [hover_u(p)] * 4, p, 10.0, method)
    assert np.max(np.abs(xs[:, L.Z] - 1.0)) < 1e-9
    assert np.max(np.abs(xs[:, L.VX:L.VZ + 1])) < 1e-9


def test_idle_motors_free_fall_at_g(p):
    # motors at idle, no lag state: z(t) = 10 - g t^2 / 2; RK4 is exact for a quadratic
    x0 = initial_state(p, position=(0.0, 0.0, 10.0))
    xs = run(x0, [0.05] * 4, p, 1.0)
    assert xs[-1, L.Z] == pytest.approx(10.0 - 0.5 * 9.81 * 1.0 ** 2, abs=1e-9)
    assert xs[-1, L.VZ] == pytest.approx(-9.81, abs=1e-9)


def test_motor_time_constant_is_one_fifteenth_s(p, airborne):
    # v = omega/(s + omega) (u - 0.05): after a step of 0.01 duty, v(1/15 s) = 0.01 (1 - e^-1)
    x0 = initial_state(p, position=(0, 0, 5.0))
    n = 40  # steps of dt = 1/600 s -> t = 1/15 s
    xs = run(x0, [0.06] * 4, p, n / 600.0, dt=1 / 600.0)
    assert xs[-1, L.V1] == pytest.approx(0.01 * (1 - math.exp(-1.0)), rel=1e-6)


@pytest.mark.parametrize("rotor, index, sign, name", [
    (2, L.P, +1, "left rotor rolls the right side down (L = (F3 - F4) l)"),
    (3, L.P, -1, "right rotor rolls the left side down"),
    (0, L.Q, +1, "rear rotor pitches the nose down (M = (F1 - F2) l)"),
    (1, L.Q, -1, "front rotor pitches the nose up"),
])
def test_moment_signs_and_size(p, airborne, rotor, index, sign, name):
    x = airborne.copy()
    dv = 0.001
    x[L.V1 + rotor] += dv
    xd = np.zeros(L.NX)
    derivatives(x, np.full(4, hover_u(p)), ZERO_F, p, xd)
    # magnitude: K l dv / J = 120 * 0.2 * 0.001 / 0.03 = 0.8 rad/s^2
    assert xd[index] == pytest.approx(sign * 120 * 0.2 * dv / 0.03, rel=1e-12), name


def test_yaw_moment_sign(p, airborne):
    # CW rotors 3 and 4 push the body CCW: N = tau3 + tau4 - tau1 - tau2 = 2 K_yaw dv -> r_dot = 2*4*dv/0.04
    x = airborne.copy()
    x[L.V1 + 2] += 0.001
    x[L.V1 + 3] += 0.001
    xd = np.zeros(L.NX)
    derivatives(x, np.full(4, hover_u(p)), ZERO_F, p, xd)
    assert xd[L.R] == pytest.approx(2 * 4.0 * 0.001 / 0.04, rel=1e-12)


def _spin_state(p):
    p = p.copy()
    p[L.JXX], p[L.JYY], p[L.JZZ] = 0.03, 0.04, 0.05   # asymmetric body
    x = initial_state(p, position=(0, 0, 1000.0), euler=(0.3, -0.2, 0.5), rates=(1.0, 0.1, 2.0))
    return p, x


def _momentum_energy(p, x):
    from sim.rotation import rotmat_from_quat
    J = np.array([p[L.JXX], p[L.JYY], p[L.JZZ]])
    w = x[L.P:L.R + 1]
    R = rotmat_from_quat(*x[L.Q0:L.Q3 + 1])
    return R @ (J * w), 0.5 * float(w @ (J * w))


def test_torque_free_spin_conserves_momentum_and_energy(p):
    # no moments (idle motors): world-frame angular momentum and rotational energy are constants
    p, x = _spin_state(p)
    H0, E0 = _momentum_energy(p, x)
    xs = run(x, [0.05] * 4, p, 10.0)
    H1, E1 = _momentum_energy(p, xs[-1])
    assert np.linalg.norm(H1 - H0) < 1e-7 * np.linalg.norm(H0)
    assert abs(E1 - E0) < 1e-7 * E0
    # the intermediate-axis (Dzhanibekov) motion really happened: body rates changed a lot
    assert np.linalg.norm(xs[-1, L.P:L.R + 1] - x[L.P:L.R + 1]) > 0.1


@pytest.mark.parametrize("method, order", [(L.RK4, 4), (L.EULER, 1)])
def test_convergence_order(p, method, order):
    # smooth airborne manoeuvre (unequal rotors, spin-up): global error ~ dt^order
    x0 = initial_state(p, position=(0, 0, 50.0), euler=(0.1, 0.05, 0.2), rates=(0.5, -0.3, 0.2), motors=0.02)
    u = [0.080, 0.078, 0.079, 0.077]
    ref = run(x0, u, p, 1.0, L.RK4, dt=0.0005)[-1]
    errs = []
    for dt in (0.01, 0.005):
        xe = run(x0, u, p, 1.0, method, dt=dt)[-1]
        errs.append(np.linalg.norm((xe - ref)[:L.V1]))
    ratio = errs[0] / errs[1]
    assert ratio == pytest.approx(2 ** order, rel=0.25)


def test_quaternion_stays_unit_through_vertical(p):
    # a pitch rate of 2 rad/s for 1.5 s passes theta = 90 deg, where Euler-angle kinematics are singular
    x = initial_state(p, position=(0, 0, 100.0), rates=(0.0, 2.0, 0.0))
    xs = run(x, [0.05] * 4, p, 1.5)
    norms = np.linalg.norm(xs[:, L.Q0:L.Q3 + 1], axis=1)
    assert np.max(np.abs(norms - 1.0)) < 1e-12
    # rotated by exactly 3 rad about body y: q = (cos 1.5, 0, sin 1.5, 0)
    assert xs[-1, L.Q0:L.Q3 + 1] == pytest.approx([math.cos(1.5), 0, math.sin(1.5), 0], abs=1e-9)


def test_thesis_kinematics_agree_near_hover(cfg):
    from sim.vehicle import vehicle_params
    pq = vehicle_params(cfg)
    pt = vehicle_params(cfg.model_copy(update={"settings": cfg.settings.model_copy(update={"kinematics": "thesis"})}))
    u = [0.0787, 0.0785, 0.0786, 0.0786]
    xq = run(initial_state(pq, position=(0, 0, 5), motors=0.0286), u, pq, 1.0)[-1]
    xt = run(initial_state(pt, position=(0, 0, 5), motors=0.0286), u, pt, 1.0)[-1]
    from sim.rotation import euler_from_quat
    assert np.allclose(euler_from_quat(*xq[L.Q0:L.Q3 + 1]), xt[L.Q0:L.Q0 + 3], atol=2e-4)
    assert np.allclose(xq[:L.VZ + 1], xt[:L.VZ + 1], atol=2e-4)


def test_resting_on_floor(p):
    x = initial_state(p)
    xs = run(x, [0.07] * 4, p, 5.0)   # thrust below weight: stays put
    assert np.all(xs[:, L.Z] == 0.0)
    assert np.all(xs[:, L.VX:L.VZ + 1] == 0.0)


def test_takes_off_when_thrust_exceeds_weight(p):
    x = initial_state(p)
    xs = run(x, [0.085] * 4, p, 2.0)
    assert xs[-1, L.Z] > 0.5
    assert np.all(xs[:, L.Z] >= 0.0)


def test_lands_without_bouncing(p):
    x = initial_state(p, position=(0, 0, 1.0))
    xs = run(x, [0.05] * 4, p, 2.0)   # dropped from 1 m
    assert np.all(xs[:, L.Z] >= 0.0)
    first = np.argmax(xs[:, L.Z] == 0.0)
    assert first > 0
    assert np.all(xs[first:, L.Z] == 0.0) and np.all(xs[first:, L.VZ] == 0.0)


def test_no_compiled_function_releases_the_gil_so_plain_refcounts_are_safe():
    """sim/__init__.py makes numba's reference counts non-atomic: safe only while no compiled function runs
    outside the GIL (nogil or parallel), since then no two threads ever count at once."""
    import importlib
    import pkgutil

    import numba
    import sim

    assert sim.plain_refcounts()          # sim was imported before numba built its runtime
    dispatchers = 0
    for info in pkgutil.walk_packages(sim.__path__, "sim."):
        for obj in vars(importlib.import_module(info.name)).values():
            if isinstance(obj, numba.core.registry.CPUDispatcher):
                dispatchers += 1
                assert not obj.targetoptions.get("nogil") and not obj.targetoptions.get("parallel"), obj
    assert dispatchers > 50
