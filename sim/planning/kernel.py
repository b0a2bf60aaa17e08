"""Compiled (numba) core of the IDVD planner: varied parameters -> polynomials -> cost terms.

One call of `evaluate` builds the path and speed-factor polynomials from the
seven varied parameters, walks the tau nodes, converts to time (eq. 68-72),
maps the acceleration to attitude and thrust by flatness (eq. 48-50), and
returns the cost terms and constraint margins.  It runs in a few microseconds
(no numpy temporaries), which is what makes a Nelder-Mead search with a few
hundred evaluations fit in the 20 ms planning budget.

Internal parameter vector z (8,), a rescaling of the thesis' seven varied numbers
(appendix C) in which the normalised arc s = tau / tau_f decouples them:
  z[0], z[1]  d2 lambda / ds2 at s = 0, 1   (= tau_f^2 * thesis' lambda''(0), lambda''(tau_f))
  z[2], z[3]  start third derivative: |d3 r/ds3| / L_ref and its direction angle (rad,
              0 = North (+x), positive towards West (+y)); horizontal (z''' = 0)
  z[4], z[5]  the same at the goal
  z[6]        kappa = arrival time / T_des; tau_f = kappa * T_des / int_0^1 ds / lambda(s)
  z[7]        re-planning only: log of the scale of lambda(0) (and its slope) relative to the
              old plan's value at the splice (0 and not varied in a fresh plan, where lambda(0) = 1)
With rest at both ends the path shape depends on z[2..5] only, the speed profile
on z[0..1] only, and the time scale on z[6] only.  An end whose jerk is given
(e.g. the current state when re-planning) uses its two slots for the fourth
derivative (snap) instead, |d4 r/ds4| / L_ref and its angle, which raises the
polynomial degree by one (eq. 60: n = d0 + df + 1 with d = 4 at that end).

Frames and units: W (x North, y West, z Up), metres, seconds, radians, newtons.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .polynomials import END_INVERSES, MAX_COEF
from .speed import _LAMBDA_END_INV

# error_model="numpy": a division by zero gives inf/nan (then a large cost) instead of raising,
# and the compiled code skips the zero checks.

# --- indices of the scalar settings array `scal` (built by problem.py) -----------
S_T_DES = 0          # desired arrival time, s
S_L_REF = 1          # jerk magnitude scale (straight distance), m
S_G = 2              # gravity, m/s^2
S_MASS = 3           # kg
S_RADIUS = 4         # vehicle radius, m
S_TILT = 5           # roll/pitch limit, rad
S_THRUST_MIN = 6     # N
S_THRUST_MAX = 7     # N
S_LAM_MIN = 8        # smallest allowed speed factor
S_COS_PSI = 9        # heading (constant), cos and sin
S_SIN_PSI = 10
S_MRG_CLEAR = 11     # search margins (buffers added while searching on few nodes)
S_MRG_TILT = 12      # rad
S_MRG_THRUST = 13    # N
S_MRG_BOUNDS = 14    # m
S_MRG_SEP = 15       # m
S_W_TIME = 16        # weights
S_W_EFFORT = 17
S_W_CLEAR = 18
S_W_ATT = 19
S_W_THRUST = 20
S_W_BOUNDS = 21
S_W_SPEED = 22
S_W_SEP = 23
S_SC_TIME = 24       # scales: a violation of one scale unit costs one weight unit
S_SC_CLEAR = 25      # m
S_SC_ATT = 26        # rad
S_SC_THRUST = 27     # N
S_SC_BOUNDS = 28     # m
S_SC_SPEED = 29      # -
S_SC_SEP = 30        # m
S_EFFORT_REF = 31    # int |a|^2 dt reference, m^2/s^3
S_OBS_MARGIN = 32    # clearance required beyond the vehicle radius from obstacles, m
S_LAM0 = 33          # lambda(0): 1, or the old plan's value at the splice when re-planning
S_DLAM0 = 34         # d lambda / ds (0): 0, or the old plan's (rescaled) value when re-planning
N_SCAL = 35
N_Z = 8              # length of the internal parameter vector

# --- cost terms returned in `terms` ----------------------------------------------
TERM_NAMES = ("time", "effort", "clearance", "attitude", "thrust", "bounds", "speed_factor", "separation")
T_TIME, T_EFFORT, T_CLEAR, T_ATT, T_THRUST, T_BOUNDS, T_SPEED, T_SEP = range(8)
N_TERMS = len(TERM_NAMES)

# --- margins returned in `margins` (positive = satisfied, before search buffers) ---
MARGIN_NAMES = ("clearance_m", "tilt_rad", "thrust_max_n", "thrust_min_n", "bounds_m", "speed_factor", "separation_m",
                "arrival_time_s")
M_CLEAR, M_TILT, M_THRUST_HI, M_THRUST_LO, M_BOUNDS, M_SPEED, M_SEP, M_TIME = range(8)
N_MARGINS = len(MARGIN_NAMES)

#: cost added when lambda <= 0 somewhere: time would run backwards, nothing else is meaningful.
INVALID_COST = 1.0e6

_GL_X, _GL_W = np.polynomial.legendre.leggauss(16)
_GL_S = 0.5 * (_GL_X + 1.0)
_GL_H = 0.5 * _GL_W
_END_INVS = np.ascontiguousarray(END_INVERSES)  # (4, 5, 5): (d0, df) = (3,3), (3,4), (4,3), (4,4)
_FACTORIAL = np.array([math.factorial(k) for k in range(MAX_COEF)], dtype=float)
_PERM = np.array([[math.perm(k, m) if m <= k else 0 for m in range(5)] for k in range(MAX_COEF)], dtype=float)
_LAM_INV = np.ascontiguousarray(_LAMBDA_END_INV)


@njit(cache=True, error_model="numpy")
def _horner(c, s):
    """Value of sum c[k] s^k."""
    p = 0.0
    for i in range(c.shape[0] - 1, -1, -1):
        p = p * s + c[i]
    return p


@njit(cache=True, error_model="numpy")
def lambda_coefficients(z0, z1, lam0, dlam0, out):
    """Fill out (6,) with lambda(s) coefficients (see speed.lambda_coefficients).

    lambda(0) = lam0, dlambda/ds(0) = dlam0 (1 and 0 except when re-planning), lambda(1) = 1,
    dlambda/ds(1) = 0, second derivatives z0, z1.
    """
    out[0] = lam0
    out[1] = dlam0
    out[2] = 0.5 * z0
    r0 = 1.0 - (lam0 + dlam0 + 0.5 * z0)
    r1 = -(dlam0 + z0)
    r2 = z1 - z0
    for i in range(3):
        out[3 + i] = _LAM_INV[i, 0] * r0 + _LAM_INV[i, 1] * r1 + _LAM_INV[i, 2] * r2


@njit(cache=True, error_model="numpy")
def time_scale(lc):
    """int_0^1 ds / lambda(s) by 16-point Gauss-Legendre (lambda > 0 assumed)."""
    acc = 0.0
    for i in range(_GL_S.shape[0]):
        acc += _GL_H[i] / _horner(lc, _GL_S[i])
    return acc


@njit(cache=True, error_model="numpy")
def build(z, bc, jerk_free, scal, coef, lc):
    """Polynomials from z.  bc (2, 4, 3): start/goal x [pos, vel, acc, jerk] in time (m, m/s, ...).

    Fills coef (3, MAX_COEF) (normalised path coefficients per axis, zero above the
    degree) and lc (6,); returns tau_f (tau units; the thesis' tau_f, not / 1000).
    The time-domain end states become s-derivatives by eq. 72 solved for them (with
    mu = ds/dt = lambda / tau_f; at a goal, lambda = 1 and lambda' = 0, this is the
    thesis' r' = v, r'' = a, r''' = j - lambda'' v in tau, times tau_f^m).
    An end with a free jerk fixes derivatives 0..2 and varies the jerk (the thesis);
    an end with a given jerk fixes 0..3 and varies the snap (d = 4 there, degree
    d0 + df + 1 = 8 or 9): seven varied numbers in every case.
    """
    lam0_scale = math.exp(z[7])
    lambda_coefficients(z[0], z[1], scal[S_LAM0] * lam0_scale, scal[S_DLAM0] * lam0_scale, lc)
    integral = time_scale(lc)
    tf = z[6] * scal[S_T_DES] / integral
    l_ref = scal[S_L_REF]
    # s-derivatives 0..4 at both ends, per axis
    der = np.zeros((2, 5, 3))
    order = np.empty(2, dtype=np.int64)
    for e in range(2):
        # speed factor at this end; mu = ds/dt = lambda / tau_f and its s-derivatives
        lam = scal[S_LAM0] * lam0_scale if e == 0 else 1.0
        dlam = scal[S_DLAM0] * lam0_scale if e == 0 else 0.0
        mu = lam / tf
        mus = dlam / tf
        muss = z[e] / tf
        mag = z[2 + 2 * e] * l_ref
        ang = z[3 + 2 * e]
        for ax in range(3):  # eq. 72 solved for the s-derivatives
            der[e, 0, ax] = bc[e, 0, ax]
            der[e, 1, ax] = bc[e, 1, ax] / mu
            der[e, 2, ax] = (bc[e, 2, ax] - mu * mus * der[e, 1, ax]) / (mu * mu)
        if jerk_free[e]:
            order[e] = 3
            der[e, 3, 0] = mag * math.cos(ang)
            der[e, 3, 1] = mag * math.sin(ang)
        else:
            order[e] = 4
            for ax in range(3):
                der[e, 3, ax] = (bc[e, 3, ax] - 3.0 * mu * mu * mus * der[e, 2, ax]
                                 - mu * (mus * mus + mu * muss) * der[e, 1, ax]) / mu**3
            der[e, 4, 0] = mag * math.cos(ang)
            der[e, 4, 1] = mag * math.sin(ang)
    d0 = order[0]
    df = order[1]
    inv = _END_INVS[(d0 - 3) * 2 + (df - 3)]
    res = np.empty(5)
    for ax in range(3):
        for k in range(MAX_COEF):
            coef[ax, k] = 0.0
        for k in range(d0 + 1):
            coef[ax, k] = der[0, k, ax] / _FACTORIAL[k]
        for m in range(df + 1):
            acc = der[1, m, ax]
            for k in range(m, d0 + 1):
                acc -= _PERM[k, m] * coef[ax, k]
            res[m] = acc
        for i in range(df + 1):
            acc = 0.0
            for m in range(df + 1):
                acc += inv[i, m] * res[m]
            coef[ax, d0 + 1 + i] = acc
    return tf


@njit(cache=True, error_model="numpy")
def _sdf(ob, x, y, z):
    """Signed distance from (x, y, z) to one packed obstacle row (obstacles.py layout)."""
    kind = int(ob[0])
    dx = x - ob[1]
    dy = y - ob[2]
    if kind == 0:  # vertical cylinder
        qr = math.sqrt(dx * dx + dy * dy) - ob[4]
        if math.isinf(ob[5]) or math.isinf(ob[6]):
            return qr
        qz = abs(z - 0.5 * (ob[5] + ob[6])) - 0.5 * (ob[6] - ob[5])
        a = max(qr, 0.0)
        b = max(qz, 0.0)
        return math.sqrt(a * a + b * b) + min(max(qr, qz), 0.0)
    if kind == 1:  # box, yawed
        lx = ob[7] * dx + ob[8] * dy
        ly = -ob[8] * dx + ob[7] * dy
        qx = abs(lx) - ob[4]
        qy = abs(ly) - ob[5]
        qz = abs(z - ob[3]) - ob[6]
        a = max(qx, 0.0)
        b = max(qy, 0.0)
        c = max(qz, 0.0)
        return math.sqrt(a * a + b * b + c * c) + min(max(qx, max(qy, qz)), 0.0)
    dz = z - ob[3]  # sphere
    return math.sqrt(dx * dx + dy * dy + dz * dz) - ob[4]


@njit(cache=True, error_model="numpy")
def evaluate(z, bc, jerk_free, scal, obstacles, bounds, others, others_meta, s_nodes, terms, margins):
    """Cost terms (terms, N_TERMS) and margins (margins, N_MARGINS) of parameters z; returns the total cost.

    obstacles (K, 9) packed rows (clearance = distance - radius - obstacle margin);
    bounds (3, 2) lab box (the vehicle's sphere must stay inside); others (V, M, 3)
    positions of other vehicles sampled every others_meta[v, 0] seconds from t = 0, others_meta[v, 1] the required
    centre-to-centre separation (m), others_meta[v, 2] the number of valid samples;
    s_nodes increasing normalised arc nodes with s[0] = 0 and s[-1] = 1.
    Penalties are exact (L1) penalties on the worst violation of each constraint,
    so a feasible z has zero penalty: w * max(0, buffer - margin) / scale.
    """
    coef = np.empty((3, MAX_COEF))
    lc = np.empty(6)
    for i in range(N_TERMS):
        terms[i] = 0.0
    n = s_nodes.shape[0]
    # speed factor first: lambda <= 0 makes time run backwards and the rest meaningless
    lam0_scale = math.exp(z[7])
    lambda_coefficients(z[0], z[1], scal[S_LAM0] * lam0_scale, scal[S_DLAM0] * lam0_scale, lc)
    lam_min = 1e300
    for k in range(n):
        lam = _horner(lc, s_nodes[k])
        if lam < lam_min:
            lam_min = lam
    for k in range(_GL_S.shape[0]):  # the time integral also samples lambda at these points
        lam = _horner(lc, _GL_S[k])
        if lam < lam_min:
            lam_min = lam
    margins[M_SPEED] = lam_min - scal[S_LAM_MIN]
    if lam_min <= 0.0 or z[6] <= 0.0:
        terms[T_SPEED] = INVALID_COST + scal[S_W_SPEED] * (scal[S_LAM_MIN] - min(lam_min, 0.0)) / scal[S_SC_SPEED]
        for i in range(N_MARGINS):
            if i != M_SPEED:
                margins[i] = -1e300
        return terms[T_SPEED] + INVALID_COST * max(0.0, -z[6])
    tf = build(z, bc, jerk_free, scal, coef, lc)
    top = MAX_COEF - 1  # highest non-zero coefficient (the degree)
    while top > 0 and coef[0, top] == 0.0 and coef[1, top] == 0.0 and coef[2, top] == 0.0:
        top -= 1
    g = scal[S_G]
    m = scal[S_MASS]
    rad = scal[S_RADIUS]
    cpsi = scal[S_COS_PSI]
    spsi = scal[S_SIN_PSI]
    inv_tf = 1.0 / tf
    n_obs = obstacles.shape[0]
    n_oth = others.shape[0]
    clear_min = np.full(max(n_obs, 1), 1e300)
    sep_min = np.full(max(n_oth, 1), 1e300)
    tilt_max = 0.0
    thr_hi = -1e300
    thr_lo = 1e300
    bnd_min = 1e300
    effort = 0.0
    t = 0.0
    prev_f = 0.0
    prev_df = 0.0
    prev_a2 = 0.0
    prev_s = 0.0
    pos = np.empty(3)
    acc = np.empty(3)
    for k in range(n):
        s = s_nodes[k]
        # lambda and d lambda/ds (Horner with derivative)
        lam = lc[5]
        dlam = 0.0
        for i in range(4, -1, -1):
            dlam = dlam * s + lam
            lam = lam * s + lc[i]
        for ax in range(3):
            p = coef[ax, top]
            dp = 0.0
            ddp = 0.0
            for i in range(top - 1, -1, -1):
                ddp = ddp * s + 2.0 * dp
                dp = dp * s + p
                p = p * s + coef[ax, i]
            pos[ax] = p
            # eq. 72 with d/ds; mu = ds/dt = lambda / tau_f
            acc[ax] = (lam * lam * ddp + lam * dlam * dp) * inv_tf * inv_tf
        # time (end-corrected trapezoid of 1/lambda) and effort (trapezoid of |a|^2)
        f = 1.0 / lam
        df = -dlam * f * f
        a2 = acc[0] * acc[0] + acc[1] * acc[1] + acc[2] * acc[2]
        if k > 0:
            h = s - prev_s
            dt = tf * (0.5 * h * (prev_f + f) + h * h / 12.0 * (prev_df - df))
            t += dt
            effort += 0.5 * (prev_a2 + a2) * dt
        prev_f = f
        prev_df = df
        prev_a2 = a2
        prev_s = s
        # flatness (eq. 50) in the heading frame: pitch from the forward, roll from the left component
        fx = cpsi * acc[0] + spsi * acc[1]
        fy = -spsi * acc[0] + cpsi * acc[1]
        fz = acc[2] + g
        fn = math.sqrt(fx * fx + fy * fy + fz * fz)
        theta = math.atan2(fx, fz)
        sphi = -fy / fn if fn > 0.0 else 0.0
        phi = math.asin(max(-1.0, min(1.0, sphi)))
        tilt = max(abs(theta), abs(phi))
        if tilt > tilt_max:
            tilt_max = tilt
        thrust = m * fn
        if thrust > thr_hi:
            thr_hi = thrust
        if thrust < thr_lo:
            thr_lo = thrust
        for ax in range(3):
            lo = pos[ax] - (bounds[ax, 0] + rad)
            hi = (bounds[ax, 1] - rad) - pos[ax]
            if lo < bnd_min:
                bnd_min = lo
            if hi < bnd_min:
                bnd_min = hi
        for j in range(n_obs):
            d = _sdf(obstacles[j], pos[0], pos[1], pos[2]) - rad - scal[S_OBS_MARGIN]
            if d < clear_min[j]:
                clear_min[j] = d
        for v in range(n_oth):
            dto = others_meta[v, 0]
            last = int(others_meta[v, 2]) - 1
            u = t / dto
            i0 = int(u)
            if i0 >= last:
                ox = others[v, last, 0]
                oy = others[v, last, 1]
                oz = others[v, last, 2]
            else:
                w = u - i0
                ox = (1.0 - w) * others[v, i0, 0] + w * others[v, i0 + 1, 0]
                oy = (1.0 - w) * others[v, i0, 1] + w * others[v, i0 + 1, 1]
                oz = (1.0 - w) * others[v, i0, 2] + w * others[v, i0 + 1, 2]
            ddx = pos[0] - ox
            ddy = pos[1] - oy
            ddz = pos[2] - oz
            d = math.sqrt(ddx * ddx + ddy * ddy + ddz * ddz) - others_meta[v, 1]
            if d < sep_min[v]:
                sep_min[v] = d
    # margins
    cm = 1e300
    pen = 0.0
    for j in range(n_obs):
        cm = min(cm, clear_min[j])
        pen += max(0.0, scal[S_MRG_CLEAR] - clear_min[j])
    margins[M_CLEAR] = cm
    terms[T_CLEAR] = scal[S_W_CLEAR] * pen / scal[S_SC_CLEAR]
    sm = 1e300
    pen = 0.0
    for v in range(n_oth):
        sm = min(sm, sep_min[v])
        pen += max(0.0, scal[S_MRG_SEP] - sep_min[v])
    margins[M_SEP] = sm
    terms[T_SEP] = scal[S_W_SEP] * pen / scal[S_SC_SEP]
    margins[M_TILT] = scal[S_TILT] - tilt_max
    terms[T_ATT] = scal[S_W_ATT] * max(0.0, scal[S_MRG_TILT] - margins[M_TILT]) / scal[S_SC_ATT]
    margins[M_THRUST_HI] = scal[S_THRUST_MAX] - thr_hi
    margins[M_THRUST_LO] = thr_lo - scal[S_THRUST_MIN]
    terms[T_THRUST] = scal[S_W_THRUST] * (max(0.0, scal[S_MRG_THRUST] - margins[M_THRUST_HI])
                                          + max(0.0, scal[S_MRG_THRUST] - margins[M_THRUST_LO])) / scal[S_SC_THRUST]
    margins[M_BOUNDS] = bnd_min
    terms[T_BOUNDS] = scal[S_W_BOUNDS] * max(0.0, scal[S_MRG_BOUNDS] - bnd_min) / scal[S_SC_BOUNDS]
    terms[T_SPEED] = scal[S_W_SPEED] * max(0.0, -margins[M_SPEED]) / scal[S_SC_SPEED]
    t_err = (z[6] - 1.0) * scal[S_T_DES]  # arrival time is exactly kappa * T_des by construction
    margins[M_TIME] = -abs(t_err)  # problem.py adds the tolerance
    terms[T_TIME] = scal[S_W_TIME] * (t_err / scal[S_SC_TIME]) ** 2
    terms[T_EFFORT] = scal[S_W_EFFORT] * effort / scal[S_EFFORT_REF]
    total = 0.0
    for i in range(N_TERMS):
        total += terms[i]
    if not math.isfinite(total):  # an overflow somewhere: never let a NaN reach the simplex
        return 10.0 * INVALID_COST
    return total


@njit(cache=True, error_model="numpy")
def evaluate_batch(zs, bc, jerk_free, scal, obstacles, bounds, others, others_meta, s_nodes, out_total):
    """Total cost of each row of zs (B, 8) into out_total (B,): used to screen initial guesses."""
    terms = np.empty(N_TERMS)
    margins = np.empty(N_MARGINS)
    for b in range(zs.shape[0]):
        out_total[b] = evaluate(zs[b], bc, jerk_free, scal, obstacles, bounds, others, others_meta, s_nodes,
                                terms, margins)


_WARM = [False]


def warm_up() -> float:
    """Compile (or load from numba's cache) every kernel once; returns the seconds it took (0 when already warm).

    Called before the planner's clock starts, so that solve times measure planning, not JIT compilation.
    """
    if _WARM[0]:
        return 0.0
    import time

    t0 = time.perf_counter()
    z = np.array([0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0])
    bc = np.zeros((2, 4, 3))
    bc[1, 0, 0] = 1.0
    scal = np.ones(N_SCAL)
    scal[S_DLAM0] = 0.0
    obstacles = np.zeros((1, 9))
    obstacles[0, 4] = 0.1
    bounds = np.array([[-5.0, 5.0], [-5.0, 5.0], [-5.0, 5.0]])
    others = np.zeros((1, 2, 3))
    meta = np.array([[1.0, 0.1, 2.0]])
    s = np.linspace(0.0, 1.0, 8)
    jf = np.array([True, True])
    evaluate(z, bc, jf, scal, obstacles, bounds, others, meta, s, np.empty(N_TERMS), np.empty(N_MARGINS))
    evaluate_batch(z[None, :], bc, jf, scal, obstacles, bounds, np.zeros((0, 1, 3)), np.zeros((0, 3)), s, np.empty(1))
    build(z, bc, jf, scal, np.empty((3, MAX_COEF)), np.empty(6))
    _WARM[0] = True
    return time.perf_counter() - t0
