"""IDVD building blocks: path polynomials (eq. 60-63), speed factor (eq. 64-67), tau -> time (eq. 68-72)."""
import math

import numpy as np
import pytest
from scipy.integrate import quad

from sim.planning.polynomials import (eval_normalized, eval_thesis, hermite_coefficients, path_coefficients,
                                      thesis_coefficients)
from sim.planning.speed import (chain_rule, eval_lambda, lambda_coefficients, node_times, thesis_node_times,
                                time_scale)

RNG_SEED = 7


@pytest.mark.parametrize("tau_f, physical", [(0.7, False), (5.0, False), (30.0, False), (30.0, True), (500.0, True)])
def test_path_polynomial_meets_boundary_conditions_up_to_third_derivative(tau_f, physical):
    """physical: derivatives of order m of the size a 3 m move over tau_f has (3 / tau_f^m), else O(1)."""
    rng = np.random.default_rng(RNG_SEED)
    size = 3.0 / tau_f ** np.arange(4) if physical else np.ones(4)
    start = rng.normal(size=4) * size
    end = rng.normal(size=4) * size
    c = path_coefficients(start, end, tau_f)
    d = eval_normalized(c, np.array([0.0, 1.0]), 3)  # s-derivatives at both ends
    scale = tau_f ** np.arange(4)  # d^m/dtau^m = d^m/ds^m / tau_f^m
    got_start = d[:, 0] / scale
    got_end = d[:, 1] / scale
    assert np.max(np.abs(got_start - start)) < 1e-9
    assert np.max(np.abs(got_end - end)) < 1e-9


def test_thesis_form_equals_normalised_form():
    """Eq. 61-62 solved in tau (thesis basis tau^k (k-3)!/k!) and the normalised solve give the same polynomial."""
    rng = np.random.default_rng(RNG_SEED + 1)
    tau_f = 12.0
    start, end = rng.normal(size=4), rng.normal(size=4)
    a = thesis_coefficients(start, end, tau_f)
    assert np.allclose(a[:4], start)  # a_0..a_3 are the start conditions (eq. 62)
    c = path_coefficients(start, end, tau_f)
    tau = np.linspace(0.0, tau_f, 9)
    for order in range(4):
        thesis = eval_thesis(a, tau, order)
        norm = eval_normalized(c, tau / tau_f, 3)[order] / tau_f**order
        assert np.allclose(thesis, norm, atol=1e-9, rtol=1e-9)
    for order, value in enumerate(end):
        assert eval_thesis(a, np.array([tau_f]), order)[0] == pytest.approx(value, abs=1e-9)


def test_speed_factor_boundary_conditions():
    l = lambda_coefficients(3.0, -5.0)
    lam, dlam, ddlam = eval_lambda(l, np.array([0.0, 1.0]), 2)
    assert np.allclose(lam, 1.0, atol=1e-12)
    assert np.allclose(dlam, 0.0, atol=1e-12)
    assert ddlam == pytest.approx([3.0, -5.0], abs=1e-12)


def test_tau_to_time_constant_speed_factor_is_identity():
    """lambda = 1 everywhere (both lambda'' = 0): t = tau, for both the integral and the thesis' eq. 69-70."""
    tau_f = 30.0
    l = lambda_coefficients(0.0, 0.0)
    s = np.linspace(0.0, 1.0, 200)
    assert np.allclose(node_times(l, s, tau_f), s * tau_f, atol=1e-12)
    assert time_scale(l) == pytest.approx(1.0, abs=1e-14)
    # a straight path at constant virtual speed 0.1 m per tau: eq. 69 gives dt = d tau
    r_prime = np.tile([0.1, 0.0, 0.0], (s.size, 1))
    r = np.outer(s * tau_f, [0.1, 0.0, 0.0])
    t = thesis_node_times(r, r_prime, np.ones_like(s), tau_f / (s.size - 1))
    assert np.allclose(t, s * tau_f, atol=1e-9)


def test_tau_to_time_variable_speed_factor_matches_quadrature_and_thesis_formula():
    tau_f = 25.0
    l = lambda_coefficients(8.0, 4.0)
    lam_of = lambda x: eval_lambda(l, np.array([x]), 0)[0][0]  # noqa: E731
    exact = tau_f * quad(lambda x: 1.0 / lam_of(x), 0.0, 1.0, epsabs=1e-13)[0]
    s = np.linspace(0.0, 1.0, 200)
    t = node_times(l, s, tau_f)
    assert t[-1] == pytest.approx(exact, abs=1e-8)
    assert tau_f * time_scale(l) == pytest.approx(exact, abs=1e-10)
    # the thesis' discrete conversion on a curved path agrees to its discretisation error
    c = path_coefficients(np.array([0.0, 0.0, 0.0, 0.01]), np.array([3.0, 0.0, 0.0, 0.0]), tau_f)
    cy = path_coefficients(np.array([0.0, 0.0, 0.0, 0.02]), np.array([0.0, 0.0, 0.0, -0.02]), tau_f)
    dx = eval_normalized(c, s, 1)
    dy = eval_normalized(cy, s, 1)
    r = np.stack([dx[0], dy[0], np.zeros_like(s)], axis=1)
    r_prime = np.stack([dx[1], dy[1], np.zeros_like(s)], axis=1) / tau_f
    lam = eval_lambda(l, s, 0)[0]
    t_thesis = thesis_node_times(r, r_prime, lam, tau_f / (s.size - 1))
    assert np.max(np.abs(t_thesis - t)) < 0.01 * exact


def test_chain_rule_against_a_known_time_law():
    """x(sigma) = sigma^3 with sigma(t) = t^2 / 2 (lam = d sigma/dt = t = sqrt(2 sigma)): x(t) = t^6 / 8."""
    t = np.array([0.5, 1.0, 1.7])
    sigma = t**2 / 2
    lam = np.sqrt(2 * sigma)
    dlam = 1.0 / np.sqrt(2 * sigma)  # d lam / d sigma
    ddlam = -(2 * sigma) ** -1.5
    vel, acc, jerk = chain_rule(lam, dlam, ddlam, 3 * sigma**2, 6 * sigma, 6.0 * np.ones_like(sigma))
    assert np.allclose(vel, 6 * t**5 / 8)
    assert np.allclose(acc, 30 * t**4 / 8)
    assert np.allclose(jerk, 120 * t**3 / 8)


def test_lambda_coefficients_kernel_matches_numpy():
    from sim.planning import kernel as K

    out = np.empty(6)
    K.lambda_coefficients(2.5, -1.0, 1.0, 0.0, out)
    assert np.allclose(out, lambda_coefficients(2.5, -1.0))
    # re-planning: lambda(0) and its slope continue the old plan
    K.lambda_coefficients(2.5, -1.0, 0.8, 0.3, out)
    assert np.allclose(out, lambda_coefficients(2.5, -1.0, 0.8, 0.3))
    lam, dlam, ddlam = eval_lambda(out, np.array([0.0, 1.0]), 2)
    assert lam == pytest.approx([0.8, 1.0]) and dlam == pytest.approx([0.3, 0.0], abs=1e-12)
    assert ddlam == pytest.approx([2.5, -1.0])
    assert K.time_scale(out) == pytest.approx(time_scale(out), rel=1e-12)
    assert math.isfinite(K.time_scale(out))


@pytest.mark.parametrize("d0, df", [(3, 3), (4, 3), (3, 4), (4, 4)])
def test_general_degree_polynomial_meets_boundary_conditions(d0, df):
    """Eq. 60 with d = 4 at an end whose jerk is imposed and whose snap is varied (re-planning)."""
    rng = np.random.default_rng(RNG_SEED + d0 * 10 + df)
    start, end = rng.normal(size=d0 + 1), rng.normal(size=df + 1)
    c = hermite_coefficients(start, end)
    assert c.size == d0 + df + 2
    d = eval_normalized(c, np.array([0.0, 1.0]), max(d0, df))
    assert np.max(np.abs(d[: d0 + 1, 0] - start)) < 1e-9
    assert np.max(np.abs(d[: df + 1, 1] - end)) < 1e-9


def test_kernel_build_matches_the_general_solve():
    """The compiled build (jerk imposed at the start, snap varied) equals hermite_coefficients."""
    from sim.planning import kernel as K

    bc = np.zeros((2, 4, 3))
    bc[0] = [[-1.0, 0.2, 1.0], [0.1, 0.02, 0.0], [0.01, -0.01, 0.0], [0.001, 0.002, 0.0]]
    bc[1, 0] = [1.5, 0.0, 1.0]
    scal = np.zeros(K.N_SCAL)
    scal[K.S_T_DES] = 20.0
    scal[K.S_L_REF] = 2.5
    scal[K.S_LAM0] = 1.0
    z = np.array([1.0, -2.0, 30.0, 0.4, 50.0, -0.7, 1.0, 0.0])
    coef = np.empty((3, K.MAX_COEF))
    lc = np.empty(6)
    tf = K.build(z, bc, np.array([False, True]), scal, coef, lc)
    assert np.allclose(coef[:, 9], 0.0)  # degree 8 = 4 + 3 + 1
    mu = 1.0 / tf  # ds/dt at the start (lambda = 1, lambda' = 0)
    for ax in range(3):
        v, a, j = bc[0, 1, ax], bc[0, 2, ax], bc[0, 3, ax]
        start = [bc[0, 0, ax], v / mu, a / mu**2, (j - mu * (mu * z[0] / tf) * v / mu) / mu**3,
                 [30.0 * 2.5 * np.cos(0.4), 30.0 * 2.5 * np.sin(0.4), 0.0][ax]]
        end = [bc[1, 0, ax], 0.0, 0.0, [50.0 * 2.5 * np.cos(-0.7), 50.0 * 2.5 * np.sin(-0.7), 0.0][ax]]
        assert np.allclose(coef[ax, :9], hermite_coefficients(np.array(start), np.array(end)), rtol=1e-10, atol=1e-9)
