"""Path polynomials of the virtual arc tau (thesis eq. 60-63, idvd.md).

Each world coordinate (W frame: x North, y West, z Up; metres) is a 7th-order
polynomial of the virtual arc tau, fixed by its value and first three
tau-derivatives at both ends (d0 = df = 3, so n = d0 + df + 1 = 7).

Two equivalent forms are provided:

* the thesis' form (eq. 61-62), coefficients a_0..a_7 of the basis
  ``tau^k * max(1, k-2)! / k!`` (1, tau, tau^2/2, tau^3/6, tau^4/24, tau^5/60,
  tau^6/120, tau^7/210); a_0..a_3 are the start conditions and a_4..a_7 solve
  the 4x4 system of eq. 62;
* the normalised form used by the planner: ``p(s) = sum_k c_k s^k`` with
  ``s = tau / tau_f`` in [0, 1].  Its end-condition matrix does not depend on
  tau_f, so its inverse is a constant and the solve is well conditioned for
  any tau_f (the thesis' tau_f is ~30, where tau^7 ~ 2e10).

A tau-derivative of order k is the s-derivative of order k divided by tau_f^k.
"""
from __future__ import annotations

import math

import numpy as np

DEGREE = 7
N_COEF = DEGREE + 1
N_BC = 4  # value and derivatives 1..3 at each end

#: Scale of the thesis' basis functions, tau^k * THESIS_BASIS[k] (eq. 61).
THESIS_BASIS = np.array([1.0 / (math.factorial(k) / math.factorial(max(1, k - 2))) for k in range(N_COEF)])


def _end_matrix() -> np.ndarray:
    """Rows: d^m/ds^m of s^k at s = 1 for m = 0..3, columns k = 4..7."""
    ks = np.arange(N_BC, N_COEF)
    rows = []
    for m in range(N_BC):
        rows.append([math.perm(int(k), m) for k in ks])
    return np.array(rows, dtype=float)


#: Constant inverse of the normalised end-condition system (c_4..c_7 from residuals).
END_MATRIX_INV = np.linalg.inv(_end_matrix())

#: highest degree used (d0 = df = 4: both ends with an imposed jerk and a varied snap)
MAX_DEGREE = 9
MAX_COEF = MAX_DEGREE + 1


def end_inverse(d0: int, df: int) -> np.ndarray:
    """Inverse of the end-condition matrix for c_{d0+1}..c_{d0+df+1}: rows m = 0..df of d^m s^k / ds^m at s = 1."""
    ks = range(d0 + 1, d0 + df + 2)
    return np.linalg.inv(np.array([[math.perm(k, m) for k in ks] for m in range(df + 1)], dtype=float))


def _end_inverses() -> np.ndarray:
    out = np.zeros((4, 5, 5))
    for d0 in (3, 4):
        for df in (3, 4):
            inv = end_inverse(d0, df)
            out[(d0 - 3) * 2 + (df - 3), : inv.shape[0], : inv.shape[1]] = inv
    return out


#: the four inverses for (d0, df) in {3, 4}^2, padded to 5 x 5, at index (d0 - 3) * 2 + (df - 3)
END_INVERSES = _end_inverses()


def hermite_coefficients(start_s: np.ndarray, end_s: np.ndarray) -> np.ndarray:
    """General form of `normalized_coefficients`: d0 + 1 start and df + 1 end s-derivatives.

    start_s (d0+1,), end_s (df+1,) -> coefficients (d0+df+2,) of the degree-(d0+df+1) polynomial (eq. 60).
    """
    start_s = np.asarray(start_s, dtype=float)
    end_s = np.asarray(end_s, dtype=float)
    d0, df = start_s.size - 1, end_s.size - 1
    low = start_s / np.array([math.factorial(k) for k in range(d0 + 1)])
    resid = end_s - np.array([sum(math.perm(k, m) * low[k] for k in range(m, d0 + 1)) for m in range(df + 1)])
    return np.concatenate([low, end_inverse(d0, df) @ resid])

#: d^m/ds^m of s^k at s = 1 for all k (rows m = 0..3): used for residuals.
_FULL_END = np.array([[math.perm(k, m) for k in range(N_COEF)] for m in range(N_BC)], dtype=float)
_FACT = np.array([1.0, 1.0, 2.0, 6.0])


def tau_to_s_derivatives(derivs_tau: np.ndarray, tau_f: float) -> np.ndarray:
    """Scale tau-derivatives [p, p', p'', p'''] (last axis) to s-derivatives: times tau_f^m."""
    derivs_tau = np.asarray(derivs_tau, dtype=float)
    return derivs_tau * tau_f ** np.arange(N_BC)


def normalized_coefficients(start_s: np.ndarray, end_s: np.ndarray) -> np.ndarray:
    """Monomial coefficients c_0..c_7 of p(s), s in [0, 1], from s-derivatives at both ends.

    start_s, end_s: arrays (..., 4) of [p, dp/ds, d2p/ds2, d3p/ds3] at s = 0 and s = 1.
    Returns (..., 8).  Vectorised over the leading axes (coordinates, candidates).
    """
    start_s = np.asarray(start_s, dtype=float)
    end_s = np.asarray(end_s, dtype=float)
    low = start_s / _FACT  # c_k = p^(k)(0) / k!
    resid = end_s - low @ _FULL_END[:, :N_BC].T
    high = resid @ END_MATRIX_INV.T
    return np.concatenate([low, high], axis=-1)


def path_coefficients(start_tau: np.ndarray, end_tau: np.ndarray, tau_f: float) -> np.ndarray:
    """Normalised coefficients from tau-derivatives [p, p', p'', p'''] at tau = 0 and tau = tau_f."""
    return normalized_coefficients(tau_to_s_derivatives(start_tau, tau_f), tau_to_s_derivatives(end_tau, tau_f))


def thesis_coefficients(start_tau: np.ndarray, end_tau: np.ndarray, tau_f: float) -> np.ndarray:
    """Coefficients a_0..a_7 of the thesis' basis (eq. 61), by solving eq. 62 directly in tau.

    Kept as the reference form of the method (and to test the normalised solve against);
    the planner uses `path_coefficients`.
    """
    start_tau = np.asarray(start_tau, dtype=float)
    end_tau = np.asarray(end_tau, dtype=float)
    tf = float(tau_f)
    lhs = np.zeros((N_COEF, N_COEF))
    lhs[:N_BC, :N_BC] = np.eye(N_BC)
    for m in range(N_BC):  # row m: d^m/dtau^m of each basis function at tau_f
        for k in range(m, N_COEF):
            lhs[N_BC + m, k] = THESIS_BASIS[k] * math.perm(k, m) * tf ** (k - m)
    rhs = np.concatenate([start_tau, end_tau], axis=-1)
    return np.linalg.solve(lhs, rhs[..., None])[..., 0] if rhs.ndim > 1 else np.linalg.solve(lhs, rhs)


def eval_thesis(a: np.ndarray, tau: np.ndarray, order: int = 0) -> np.ndarray:
    """Evaluate d^order/dtau^order of the thesis-form polynomial with coefficients a (8,)."""
    tau = np.asarray(tau, dtype=float)
    out = np.zeros_like(tau)
    for k in range(order, N_COEF):
        out = out + a[k] * THESIS_BASIS[k] * math.perm(k, order) * tau ** (k - order)
    return out


def eval_normalized(c: np.ndarray, s: np.ndarray, max_order: int = 3) -> np.ndarray:
    """Evaluate p(s) and its s-derivatives up to max_order.

    c: (..., n) coefficients; s: (M,) points.  Returns (max_order + 1, ..., M).
    """
    c = np.asarray(c, dtype=float)
    s = np.asarray(s, dtype=float)
    n = c.shape[-1]
    powers = np.empty((n, s.size))  # s^k by repeated products (much cheaper than a float power)
    powers[0] = 1.0
    for k in range(1, n):
        np.multiply(powers[k - 1], s, out=powers[k])
    out = []
    for m in range(max_order + 1):
        k = np.arange(m, n)
        fac = np.array([math.perm(int(kk), m) for kk in k], dtype=float)
        out.append((c[..., m:] * fac) @ powers[: n - m])
    return np.stack(out)
