"""Savitzky-Golay kernels and their "matched" smoothing kernels.

A derivative estimated by an SG filter from samples of a signal x (spacing
`dt_coarse`) is a weighted average of the derivative x^(d) itself:
    sum_i h_i x(i dt_coarse) = integral K_d(s) x^(d)(s) ds,
    K_d(s) = sum_{i dt_coarse > s} h_i (i dt_coarse - s)^(d-1) / (d-1)!     (Peano kernel)
`matched_kernel` samples K_d on a fine grid (spacing `dt_fine`, hat-function
weights), so that a rate signal measured by another sensor (gyro for the
attitude derivative, accelerometer for the position's second derivative, or
the model's prediction for the gyro derivative) can be smoothed by exactly the
filter the differentiated signal went through.  Both sides of every comparison
then see the same frequency response, and the residual is model error, not
filter error.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.linalg import lstsq
from scipy.ndimage import correlate1d

SUBSAMPLES = 64   # integration points per fine step when sampling the Peano kernel
DBL_EPSILON = float(np.finfo(np.float64).eps)   # scipy.ndimage's symmetry tolerance on a kernel's weights


def odd_window(duration_s: float, dt: float, minimum: int = 5) -> int:
    """An odd number of samples spanning about duration_s."""
    n = int(round(duration_s / dt))
    n = max(n, minimum)
    return n if n % 2 == 1 else n + 1


def savgol_dot(window: int, order: int, deriv: int, delta: float) -> np.ndarray:
    """scipy.signal.savgol_coeffs(window, order, deriv=deriv, delta=delta, use="dot"), the same arithmetic
    (its least squares through scipy.linalg.lstsq at the same cutoff), bit for bit (tests/test_diagnosis_model.py):
    importing scipy.signal costs 0.7 s of every process, the fit pool's forkserver included."""
    if order >= window:
        raise ValueError("polyorder must be less than window_length.")
    halflen, rem = divmod(window, 2)
    pos = halflen - 0.5 if rem == 0 else halflen
    if deriv > order:
        return np.zeros(window)
    x = np.arange(-pos, window - pos, dtype=np.float64)
    A = x ** np.arange(order + 1, dtype=np.float64).reshape(-1, 1)
    y = np.zeros(order + 1)
    y[deriv] = float(math.factorial(deriv)) / (delta ** deriv)
    coeffs, _, _, _ = lstsq(A, y, cond=np.finfo(np.float64).eps * max(A.shape[-1], A.shape[-2]))
    return coeffs


@njit(cache=True)
def first_order_filter(b0: float, b1: float, a1: float, x: np.ndarray, z0: float) -> np.ndarray:
    """scipy.signal.lfilter([b0, b1], [1, a1], x, zi=[z0])[0] (its transposed direct form, the same products
    and sums in the same order, bit for bit): y[n] = z + b0 x[n], then z = x[n] b1 - y[n] a1."""
    y = np.empty_like(x)
    z = z0
    for n in range(len(x)):
        yn = z + b0 * x[n]
        z = x[n] * b1 - yn * a1
        y[n] = yn
    return y


def sg_kernel(window: int, deriv: int, dt: float, order: int | None = None) -> np.ndarray:
    """SG weights in 'dot' orientation: y[c] = sum_j h[j] x[c - W + j] (W = window // 2)."""
    order = order if order is not None else max(2, deriv)
    return savgol_dot(window, order, deriv, dt)


def matched_kernel(h: np.ndarray, deriv: int, dt_coarse: float, dt_fine: float) -> np.ndarray:
    """Fine-grid weights w (dot orientation, centred) with sum_k w_k y(k dt_fine) = SG derivative of the integral of y."""
    W = len(h) // 2
    pos = (np.arange(len(h)) - W) * dt_coarse
    half = int(math.ceil(W * dt_coarse / dt_fine)) + 1
    k = np.arange(-half, half + 1)
    # hat function of fine sample k spans [(k-1) dt, (k+1) dt]; integrate K_d times the hat numerically
    u = (np.arange(2 * SUBSAMPLES) + 0.5) / SUBSAMPLES - 1.0          # in units of dt_fine, in (-1, 1)
    hat = 1.0 - np.abs(u)
    s = (k[:, None] + u[None, :]) * dt_fine                              # (nk, 2*SUB)
    diff = pos[None, None, :] - s[:, :, None]                            # i dt_coarse - s
    fac = math.factorial(deriv - 1)
    Kd = np.where(diff > 0, h[None, None, :] * diff ** (deriv - 1) / fac, 0.0).sum(axis=2)
    w = (Kd * hat[None, :]).sum(axis=1) * dt_fine / SUBSAMPLES
    return w


def apply_kernel(x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """y[c] = sum_j w[j] x[c - W + j] along axis 0 (zero outside: callers drop the edges)."""
    return correlate1d(np.asarray(x, float), w, axis=0, mode="constant", cval=0.0)


@njit(cache=True)
def correlate_at(x: np.ndarray, w: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """apply_kernel(x, w)[rows] for a 1-D x, computed at those rows only: scipy.ndimage's correlate1d arithmetic
    (ni_filters.c NI_Correlate1D: an odd kernel symmetric or antisymmetric within DBL_EPSILON adds or subtracts
    the mirrored samples before the product; zeros outside x), bit for bit (tests/test_diagnosis_model.py).  A fit
    smooths a motor state for every Jacobian column that moves a motor lag: at the comparison rows only, and
    without correlate1d's per-call overhead."""
    n = w.shape[0]
    size1 = n // 2
    size2 = n - size1 - 1
    sym = 0
    if n & 1:
        sym = 1
        for ii in range(1, size1 + 1):
            if abs(w[size1 + ii] - w[size1 - ii]) > DBL_EPSILON:
                sym = 0
                break
        if sym == 0:
            sym = -1
            for ii in range(1, size1 + 1):
                if abs(w[size1 + ii] + w[size1 - ii]) > DBL_EPSILON:
                    sym = 0
                    break
    m = x.shape[0]
    out = np.empty(rows.shape[0])
    for r in range(rows.shape[0]):
        c = rows[r]
        if sym != 0:
            acc = x[c] * w[size1]
            for jj in range(-size1, 0):
                a = x[c + jj] if 0 <= c + jj < m else 0.0
                b = x[c - jj] if 0 <= c - jj < m else 0.0
                acc += ((a + b) if sym > 0 else (a - b)) * w[size1 + jj]
        else:
            acc = (x[c + size2] if c + size2 < m else 0.0) * w[size1 + size2]
            for jj in range(-size1, size2):
                acc += (x[c + jj] if 0 <= c + jj < m else 0.0) * w[size1 + jj]
        out[r] = acc
    return out


def smooth_segments(x: np.ndarray, w: np.ndarray, segments: list[tuple[int, int]]) -> np.ndarray:
    """apply_kernel within each [i0, i1) segment; NaN within half a kernel of a segment edge."""
    out = np.full(np.shape(x), np.nan)
    W = len(w) // 2
    for i0, i1 in segments:
        if i1 - i0 <= 2 * W:
            continue
        y = apply_kernel(x[i0:i1], w)
        y[:W] = np.nan
        y[len(y) - W:] = np.nan
        out[i0:i1] = y
    return out
