"""The linearized loops of sim/control/stability.py against hand-derived numbers, and against the simulator.

Height loop (sim/control/altitude.py) about hover, without the sonar filter:
    z'' = b w / (s + w) u,   u = kp e + ki int e - kd z'
    => s^4 + w s^3 + b w kd s^2 + b w kp s + b w ki = 0
with b = 4 K / m = 480 / 1.4 m/s^2 per duty (Table 4: K = 120 N per duty per rotor) and
w = 15 rad/s the motor bandwidth.  Routh-Hurwitz for s^4 + a3 s^3 + a2 s^2 + a1 s + a0:
stable iff all a_i > 0, a3 a2 > a1 and a3 a2 a1 > a1^2 + a3^2 a0, so kp must lie between the
two roots of a1^2 - a3 a2 a1 + a3^2 a0 = 0 (a1 = b w kp): kp = 0 is unstable whatever ki > 0.
"""
import math

import numpy as np
import pytest

from sim.config import load_sim_config
from sim.control.gains import gains_for
from sim.control.stability import (_rigid, attitude_loop, flight_loops, height_loops, margins, pid_filtered_loop,
                                   position_loops)

B_Z = 480.0 / 1.4     # m/s^2 per duty
W_MOTOR = 15.0        # rad/s


@pytest.fixture(scope="module")
def qball():
    sim = load_sim_config()
    return sim.vehicle, gains_for(sim.vehicle)


def _with(g, section, **values):
    return g.model_copy(update={section: getattr(g, section).model_copy(update=values)})


def test_height_plant_from_the_vehicle_file(qball):
    vehicle, _ = qball
    num, den = _rigid(float(vehicle.airframe.channel_gain[0, 0]) / vehicle.mass_kg, vehicle.airframe.mean_bandwidth_rad_s)
    assert num[0] == pytest.approx(B_Z * W_MOTOR)
    np.testing.assert_allclose(den, [0, 0, W_MOTOR, 1.0])


def test_height_characteristic_polynomial_by_hand():
    kp, ki, kd = 0.0062, 0.0032, 0.006          # Table 8
    loop = pid_filtered_loop("height", kp, ki, kd, None, _rigid(B_Z, W_MOTOR))
    bw = B_Z * W_MOTOR
    np.testing.assert_allclose(np.trim_zeros(loop.characteristic(), "b"), [bw * ki, bw * kp, bw * kd, W_MOTOR, 1.0])
    # the same numbers: 16.457 + 31.886 s + 30.857 s^2 + 15 s^3 + s^4
    np.testing.assert_allclose([bw * ki, bw * kp, bw * kd], [16.457, 31.886, 30.857], rtol=1e-4)
    assert margins(loop).stable


def test_height_loop_loses_stability_at_the_routh_hurwitz_kp():
    ki, kd = 0.0032, 0.006
    bw = B_Z * W_MOTOR
    a3, a2, a0 = W_MOTOR, bw * kd, bw * ki
    disc = math.sqrt((a3 * a2) ** 2 - 4 * a3 ** 2 * a0)
    kp_lo, kp_hi = (a3 * a2 - disc) / 2 / bw, (a3 * a2 + disc) / 2 / bw
    assert kp_lo == pytest.approx(0.0015834, rel=1e-4) and kp_hi == pytest.approx(0.088417, rel=1e-4)
    for kp, stable in ((0.0, False), (0.98 * kp_lo, False), (1.02 * kp_lo, True), (0.0062, True),
                       (0.98 * kp_hi, True), (1.02 * kp_hi, False)):
        m = margins(pid_filtered_loop("height", kp, ki, kd, None, _rigid(B_Z, W_MOTOR)))
        assert m.stable is stable, kp
    # at kp_lo the characteristic polynomial has a pair on the imaginary axis: s = +-j sqrt(a1 / a3)
    a1 = bw * kp_lo
    loop = pid_filtered_loop("height", kp_lo, ki, kd, None, _rigid(B_Z, W_MOTOR))
    poles = loop.poles()
    near = poles[np.argmin(np.abs(poles.real))]
    assert abs(near.real) < 1e-6 and abs(abs(near.imag) - math.sqrt(a1 / a3)) < 1e-6


def test_height_loop_of_the_flight_software_refuses_kp_zero(qball):
    vehicle, g = qball
    loops = height_loops(_with(g, "height", kp=0.0), vehicle)
    assert all(not margins(loop).stable for loop in loops)
    assert all(margins(loop).stable for loop in height_loops(g, vehicle))


@pytest.mark.parametrize("q, r", [([400.0, 4.0, 0.0, 25.0], 1e4), ([1.0, 1.0, 0.0, 1.0], 1.0), ([2000.0, 1.0, 5.0, 900.0], 400.0)])
def test_lqr_loop_keeps_the_kalman_margin(qball, q, r):
    """|1 + L(jw)| >= 1 for an LQR loop (Kalman's inequality): phase margin at least 60 deg, for any weights."""
    vehicle, g = qball
    g = _with(g, "inner_lqr", q=q, r=r)
    loop, (tn, td) = attitude_loop(g, vehicle, "pitch")
    m = margins(loop)
    assert m.stable and m.phase_margin_deg >= 60.0 - 0.5
    assert np.min(np.abs(1 + loop.response())) >= 1 - 1e-6
    # the closed loop follows a constant attitude command exactly (integral state): T(0) = 1
    assert np.polynomial.polynomial.polyval(0, tn) / np.polynomial.polynomial.polyval(0, td) == pytest.approx(1.0)


def test_shipped_gains_pass_and_position_kp_50_does_not(qball):
    vehicle, g = qball
    for controller in ("quanser", "pid"):
        assert all(margins(loop).stable for loop in flight_loops(g.model_copy(update={"controller": controller}), vehicle))
    for kp in (2.0, 50.0):          # 50 is 63 x Table 8's 0.7988
        assert not margins(position_loops(_with(g, "position", kp=kp), vehicle, "pitch")[0]).stable


def _hover_pitch_std_deg(g, seconds=40.0):
    from sim.flight import Flight
    from sim.guidance.waypoints import Waypoint
    sim = load_sim_config()
    f = Flight(sim, g, [Waypoint(0, 0, 0.8, 0, 5), Waypoint(0.1, 0, 0.8, 0, 60)], seed=0)
    f.set_input("throttle", 0.6)
    log = f.run(seconds)
    c = {n: i for i, n in enumerate(f.columns)}
    late = log[:, c["t"]] > seconds - 15
    return math.degrees(float(np.std(log[late, c["true_pitch"]])))


@pytest.mark.slow
def test_the_margin_predicts_the_simulators_ringing(qball):
    """The Quanser position loop at Table 8's kd (0.69) has 1.5 dB of gain margin; the model puts the edge near
    kd = 0.85, where the simulator (nonlinear, sensors, 200 Hz, tilt limit) rings at about 1 Hz with degrees of
    pitch, ten times the nominal hover's; half the damping gain (0.5, margin 3.4 dB) is quieter still."""
    vehicle, g = qball
    m = {kd: margins(position_loops(_with(g, "position", kd=kd), vehicle, "pitch")[0]) for kd in (0.5, 0.69, 0.85)}
    assert m[0.5].gain_margin_db > m[0.69].gain_margin_db > 1.0 > m[0.85].gain_margin_db
    std = {kd: _hover_pitch_std_deg(_with(g, "position", kd=kd)) for kd in (0.5, 0.69, 0.85)}
    assert std[0.85] > 1.0 and std[0.85] > 5 * std[0.69] and std[0.5] < std[0.69]
