"""Motor states reconstructed from the recorded PWM: v_i, the first-order lag of the duty above idle.

model.md eq. 20-21: v_dot = omega (c - v), c = clip(u, pwm_min, pwm_max) - idle,
c >= 0.  The PWM u_k logged at row k is held over [t_k, t_k+1], so the state at
row k+1 is exactly v_k+1 = a v_k + (1 - a) c_k with a = exp(-omega dt) (the
simulator's RK4 agrees to 1e-8; a recording flown with the Euler integrator
uses a = 1 - omega dt).  Each segment starts from v = c (the lag settled), and
the rows within `settle_s` of a segment start are not compared.

`MotorBank` caches the smoothed states at the comparison rows per (rotor,
omega, idle), because a fit perturbs one rotor's bandwidth at a time.
"""
from __future__ import annotations

from collections import OrderedDict

import numpy as np
from numba import njit

from sim.diagnosis.kernels import correlate_at, first_order_filter

CACHE_PER_MOTOR = 48


def motor_states(u: np.ndarray, segments, omega: float, idle: float, pwm_min: float, pwm_max: float,
                 dt: float, euler: bool = False) -> np.ndarray:
    """v (n,) for one rotor's PWM u (n,) on a uniform grid (spacing dt, s) split into segments."""
    a = 1.0 - omega * dt if euler else float(np.exp(-omega * dt))
    segs = np.asarray(segments, dtype=np.int64).reshape(-1, 2)
    # contiguous (a PWM column is a strided view): numba compiles one layout, and the strided one takes 3 s
    return _motor_states(np.ascontiguousarray(u, dtype=float), segs, a, float(idle), float(pwm_min), float(pwm_max))


@njit(cache=True)
def _motor_states(u, segments, a, idle, pwm_min, pwm_max):
    """c = max(clip(u, pwm_min, pwm_max) - idle, 0) (numpy's clip and maximum: NaN kept), then per segment
    y[k] = a y[k-1] + (1 - a) c[k-1], y[0] = c[0] (lfilter([0, 1 - a], [1, -a], zi=[c[0]])); rows outside every
    segment are left unset, as np.empty leaves them."""
    c = np.empty(u.shape[0])
    for k in range(u.shape[0]):
        x = u[k]
        if x < pwm_min:
            x = pwm_min
        if x > pwm_max:
            x = pwm_max
        x = x - idle
        if x < 0.0:
            x = 0.0
        c[k] = x
    v = np.empty_like(c)
    for s in range(segments.shape[0]):
        i0, i1 = segments[s, 0], segments[s, 1]
        seg = c[i0:i1]
        y = first_order_filter(0.0, 1.0 - a, -a, seg, seg[0])
        y[0] = seg[0]
        v[i0:i1] = y
    return v


class MotorBank:
    """Smoothed motor-state powers S[v_i^k] at the comparison rows, cached per (rotor, omega, idle, k).

    Thrust and torque are polynomials in v (sim/airframe.py), and smoothing is linear,
    so S[F(v)] = sum_k c_k S[v^k] exactly: `loads` returns the smoothed rotor thrusts
    and torques of the nominal polynomials (before gain, battery and ground-effect factors).
    """

    def __init__(self, pwm: np.ndarray, segments, rows: np.ndarray, kernel: np.ndarray, pwm_min: float,
                 pwm_max: float, dt: float, euler: bool = False):
        self.pwm, self.segments, self.rows, self.kernel = pwm, segments, rows, kernel
        self.pwm_min, self.pwm_max, self.dt, self.euler = pwm_min, pwm_max, dt, euler
        self.n = pwm.shape[1]
        self._cache: list[OrderedDict] = [OrderedDict() for _ in range(self.n)]
        self._raw: OrderedDict = OrderedDict()       # (rotor, omega, idle) -> v: the powers of one state share it
        self._loads: OrderedDict = OrderedDict()     # (omegas, idle, polynomials) -> (F, tau): most of a fit's
        # evaluations move neither the motors' lag nor the idle, and get the sums of the last ones back

    def raw(self, i: int, omega: float, idle: float) -> np.ndarray:
        """Rotor i's motor states v on the whole grid (cached for the last few lags and idles; do not write)."""
        key = (i, float(omega), float(idle))
        v = self._raw.get(key)
        if v is None:
            v = motor_states(self.pwm[:, i], self.segments, omega, idle, self.pwm_min, self.pwm_max, self.dt,
                             self.euler)
            self._raw[key] = v
            if len(self._raw) > 2 * self.n:
                self._raw.popitem(last=False)
        return v

    def smoothed(self, i: int, omega: float, idle: float, power: int = 1) -> np.ndarray:
        key = (float(omega), float(idle), int(power))
        c = self._cache[i]
        if key in c:
            c.move_to_end(key)
            return c[key]
        v = np.ones(len(self.pwm)) if power == 0 else self.raw(i, omega, idle) ** power
        out = correlate_at(v, self.kernel, self.rows)
        c[key] = out
        if len(c) > CACHE_PER_MOTOR:
            c.popitem(last=False)
        return out

    def all(self, omegas, idle: float) -> np.ndarray:
        return np.column_stack([self.smoothed(i, omegas[i], idle) for i in range(self.n)])

    def loads(self, omegas, idle: float, thrust_poly: np.ndarray, torque_poly: np.ndarray):
        """Smoothed nominal thrusts (rows, N), N, and torques (rows, N), N m, for bandwidths omegas (N,).

        The arrays returned are cached: callers must not write into them."""
        key = (np.asarray(omegas, dtype=float).tobytes(), float(idle), thrust_poly.tobytes(), torque_poly.tobytes())
        hit = self._loads.get(key)
        if hit is not None:
            self._loads.move_to_end(key)
            return hit
        F = np.empty((len(self.rows), self.n))
        tau = np.empty((len(self.rows), self.n))
        for i in range(self.n):
            f, t = np.zeros(len(self.rows)), np.zeros(len(self.rows))      # a rotor's sums, then its column
            for k in range(thrust_poly.shape[1]):
                if thrust_poly[i, k] == 0.0 and torque_poly[i, k] == 0.0:
                    continue
                sk = self.smoothed(i, omegas[i], idle, k)
                f += thrust_poly[i, k] * sk
                t += torque_poly[i, k] * sk
            F[:, i], tau[:, i] = f, t
        self._loads[key] = (F, tau)
        if len(self._loads) > CACHE_PER_MOTOR:
            self._loads.popitem(last=False)
        return F, tau
