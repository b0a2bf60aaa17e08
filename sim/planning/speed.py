"""Speed factor lambda(tau) = d tau / d t and the tau-to-time conversion (thesis eq. 64-72).

lambda is a 5th-order polynomial with lambda = 1 and lambda' = 0 at both ends and
the two end second derivatives as varied parameters (eq. 65-67).  As for the
path, the planner writes it in the normalised arc s = tau / tau_f:
``lambda(s) = sum_k l_k s^k`` with ``d2 lambda/ds2 = tau_f^2 * lambda''(tau)``.

Time along the path (eq. 69-71): the speed is V = lambda |r'| and ds_path/dt = V,
so dt = |r'| d tau / V = d tau / lambda: the elapsed time depends on lambda alone,
``t(s) = tau_f * integral_0^s ds / lambda(s)``.  `node_times` integrates it with
the end-corrected trapezoid rule (exact for cubics, error O(h^4));
`thesis_node_times` is the thesis' discrete form of eq. 69-71 and agrees with it
to the discretisation error.
"""
from __future__ import annotations

import numpy as np

#: (l_3, l_4, l_5) from the end residuals (lambda(1) - ..., lambda'(1) - ..., lambda''(1) - ...).
_LAMBDA_END_INV = np.linalg.inv(np.array([[1.0, 1.0, 1.0], [3.0, 4.0, 5.0], [6.0, 12.0, 20.0]]))


def lambda_coefficients(d2_start_s: float, d2_end_s: float, lam0: float = 1.0, dlam0_s: float = 0.0) -> np.ndarray:
    """Monomial coefficients l_0..l_5 of lambda(s) with lambda(0)=lambda(1)=1, lambda'(0)=lambda'(1)=0.

    d2_start_s, d2_end_s: d2 lambda / ds2 at s = 0 and s = 1 (dimensionless;
    = tau_f^2 times the thesis' lambda''(0), lambda''(tau_f)).  lam0, dlam0_s: lambda
    and d lambda/ds at s = 0 when they are not 1 and 0 (re-planning continues the
    old plan's speed factor, replan.py).
    """
    a = float(d2_start_s)
    b = float(d2_end_s)
    high = _LAMBDA_END_INV @ np.array([1.0 - (lam0 + dlam0_s + a / 2.0), -(dlam0_s + a), b - a])
    return np.array([lam0, dlam0_s, a / 2.0, *high])


def eval_lambda(l: np.ndarray, s: np.ndarray, max_order: int = 2) -> np.ndarray:
    """lambda(s) and its s-derivatives up to max_order: array (max_order + 1, M)."""
    from .polynomials import eval_normalized

    return eval_normalized(l, s, max_order)


def node_times(l: np.ndarray, s: np.ndarray, tau_f: float) -> np.ndarray:
    """Time t(s) in seconds at increasing nodes s (s[0] = 0), from t = tau_f * int ds / lambda.

    Uses the end-corrected trapezoid (Hermite) rule on each interval:
    int f = h/2 (f_a + f_b) + h^2/12 (f'_a - f'_b) with f = 1/lambda, f' = -lambda'/lambda^2.
    """
    lam, dlam = eval_lambda(l, s, 1)
    f = 1.0 / lam
    df = -dlam / lam**2
    h = np.diff(s)
    inc = 0.5 * h * (f[:-1] + f[1:]) + h**2 / 12.0 * (df[:-1] - df[1:])
    return tau_f * np.concatenate([[0.0], np.cumsum(inc)])


_GL_X, _GL_W = np.polynomial.legendre.leggauss(16)


def time_scale(l: np.ndarray) -> float:
    """I = int_0^1 ds / lambda(s), so that the arrival time is t_f = tau_f * I (Gauss-Legendre, 16 points)."""
    s = 0.5 * (_GL_X + 1.0)
    lam = eval_lambda(l, s, 0)[0]
    return float(0.5 * np.sum(_GL_W / lam))


def thesis_node_times(r: np.ndarray, r_prime: np.ndarray, lam: np.ndarray, d_tau: float) -> np.ndarray:
    """The thesis' conversion (eq. 69-70): dt_j = 2 |r_j - r_{j-1}| / (V_j + V_{j-1}), V = lambda |r'|.

    r: (N, 3) positions at equally spaced tau nodes, r_prime: (N, 3) d r / d tau,
    lam: (N,) speed factor, d_tau: node spacing.  Returns t (N,), seconds.  Where
    the vehicle does not move (V_j + V_{j-1} = 0) the step is undefined; it is
    then taken as d_tau / mean(lambda), the limit of the same formula.
    """
    v = lam * np.linalg.norm(r_prime, axis=1)
    ds = np.linalg.norm(np.diff(r, axis=0), axis=1)
    vv = v[1:] + v[:-1]
    still = vv <= 0.0
    dt = np.where(still, 2.0 * d_tau / (lam[1:] + lam[:-1]), 2.0 * ds / np.where(still, 1.0, vv))
    return np.concatenate([[0.0], np.cumsum(dt)])


def thesis_lambda_from_times(t: np.ndarray, d_tau: float) -> np.ndarray:
    """Eq. 71: the node speed factor lambda_j = d_tau / dt_j (j >= 1)."""
    return d_tau / np.diff(t)


def chain_rule(lam: np.ndarray, dlam: np.ndarray, ddlam: np.ndarray,
               d1: np.ndarray, d2: np.ndarray, d3: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 72: time derivatives from derivatives w.r.t. a virtual argument sigma, lam = d sigma / dt.

    lam, dlam = d lam / d sigma, ddlam = d2 lam / d sigma2 (broadcast against d1..d3);
    d1..d3: first three sigma-derivatives of the output.  Returns (velocity,
    acceleration, jerk) in m/s, m/s^2, m/s^3:
    x_dot = lam x', x_ddot = lam^2 x'' + lam lam' x',
    x_dddot = lam^3 x''' + 3 lam^2 lam' x'' + lam (lam'^2 + lam lam'') x'.
    """
    vel = lam * d1
    acc = lam**2 * d2 + lam * dlam * d1
    jerk = lam**3 * d3 + 3.0 * lam**2 * dlam * d2 + lam * (dlam**2 + lam * ddlam) * d1
    return vel, acc, jerk
