"""The nominal model plus the effect vocabulary, evaluated against the measured signals.

Two groups of residual rows:

* physics (equation error, rows on the log grid every 1/physics_rate_hz):
  the accelerometer's specific force and the gyro's derivative against what
  the model predicts from the recorded PWM through the motor lag.  The model
  is model.md's with the canonical effects of diagnosis.md, identical to
  `sim.dynamics.derivatives` (a test checks):
      F_i = (1 + d_i) F_i(v_i) (V/V_ref)^n ge(h),  tau_i = (1 + d_i) tau_i(v_i) (V/V_ref)^n
      (F_i(v), tau_i(v) the airframe's polynomials; Qball-X4: K v, K_yaw v)
      ge(h) = 1/(1 - (R/(4h))^2), h = max(z + rotor_h, R/2)
      f_B = (0, 0, T/m) + R^T (f_wind - D v_W) / m            (accelerometer, m/s^2)
      w_dot = J^-1 (M - w x J w), M = sum_i (y_i F_i, -x_i F_i, -s_i tau_i) + (-dy T, dx T, 0)
      (hub (x_i, y_i), spin s_i = +1 counter-clockwise; Qball-X4: (l(F3-F4), l(F1-F2), tau3+tau4-tau1-tau2))
  Both sides are smoothed by the same kernel: the gyro is differentiated by a
  Savitzky-Golay filter and the model's angular acceleration smoothed by that
  filter's matched kernel (`kernels.matched_kernel`), so no filter error is left.
* consistency (rows at delivered motion-capture samples every 1/consistency_rate_hz):
  gyro against the body rate of the motion-capture attitude, accelerometer
  against the motion-capture acceleration rotated into B, motion-capture
  height against the tilt-corrected sonar.  The IMU side is smoothed by the
  kernels matched to the motion-capture derivative filters; the motion capture
  is delayed by delay_s and reads mocap_z = scale z + offset.

`Model.residuals(theta, channels)` returns each channel's residual (NaN-free on
its valid rows), `theta` laid out by `effects.Vocabulary`.
"""
from __future__ import annotations

from collections import OrderedDict

import numpy as np
from numba import njit
from scipy.ndimage import maximum_filter1d

from sim.airframe import Airframe
from sim.config import SimConfig
from sim.diagnosis.attitude import rotmat, world_to_body
from sim.diagnosis.effects import CHANNELS, CONSISTENCY, PHYSICS, Vocabulary
from sim.effects import Quantities
from sim.diagnosis.kernels import matched_kernel, odd_window, sg_kernel, smooth_segments
from sim.diagnosis.motors import MotorBank
from sim.diagnosis.settings import DiagnosisSettings
from sim.diagnosis.signals import Signals

DELAY_RANGE_S = (0.0, 0.12)   # masks are valid for any motion-capture delay in this range


def rotor_loads(F0: np.ndarray, tau0: np.ndarray, gain: np.ndarray, bat: np.ndarray, ge: np.ndarray):
    """Thrusts F (n, N), N, and reaction torques tau (n, N), N m, from the nominal rotor loads F0, tau0 (n, N).

    gain: per-rotor multiplier (1 + d_i of motor_gain_mismatch); bat: (V/V_ref)^n per row (battery_sag);
    ge: ground-effect factor per row (thrust only, as sim.dynamics).
    """
    F, tau, _ = _scaled_loads(np.ascontiguousarray(F0, float), np.ascontiguousarray(tau0, float),
                              np.asarray(gain, float), np.asarray(bat, float), np.asarray(ge, float), True)
    return F, tau


@njit(cache=True)
def _scaled_loads(F0, tau0, gain, bat, ge, scaled):
    """F = F0 gain (bat ge), tau = tau0 gain bat and T = the row sums of F (left to right), in numpy's order of
    operations (bit for bit the array expressions they replace); scaled False: F = F0 gain, tau = tau0 gain."""
    n, N = F0.shape
    F = np.empty((n, N))
    tau = np.empty((n, N))
    T = np.empty(n)
    for i in range(n):
        s = bat[i] * ge[i] if scaled else 1.0
        t = 0.0
        for j in range(N):
            if scaled:
                F[i, j] = F0[i, j] * gain[j] * s
                tau[i, j] = tau0[i, j] * gain[j] * bat[i]
            else:
                F[i, j] = F0[i, j] * gain[j]
                tau[i, j] = tau0[i, j] * gain[j]
            t = F[i, j] if j == 0 else t + F[i, j]
        T[i] = t
    return F, tau, T


def ground_effect_factor(z: np.ndarray, radius_m: float, rotor_h: float) -> np.ndarray:
    """1/(1 - (R/(4h))^2), h = z + rotor_h held >= R/2 (diagnosis.md); 1 when R = 0."""
    if radius_m <= 0.0:
        return np.ones(np.shape(z))
    h = np.maximum(z + rotor_h, 0.5 * radius_m)
    r = radius_m / (4.0 * h)
    return 1.0 / (1.0 - r * r)


def rigid_body(F: np.ndarray, tau: np.ndarray, R: np.ndarray, vel: np.ndarray, w: np.ndarray, mass: float,
               J, airframe: Airframe, cg, drag, wind, vz_scale: float = 1.0, *, drag_height_m: float = 0.0,
               aero=None):
    """Body specific force (n, 3), m/s^2, and angular acceleration (n, 3), rad/s^2 (model.md + diagnosis.md).

    R: body-to-world (n, 3, 3); vel: velocity in W (n, 3), m/s (vz divided by vz_scale); w: body rates (n, 3);
    the rotors' moments from the airframe's hub positions and spins (sim/airframe.py, as sim.dynamics);
    the drag acts drag_height_m above the CG (vehicle file), its moment (-h F_By, h F_Bx, 0);
    aero: (rate_damp, flap_damp, tv_drag, vel_drag_b) of the vehicle's discovered terms (sim/effects/discovered.py).
    One compiled pass over the rows (`_rigid_body_rows`): a fit evaluates this some 25,000 times per flight.
    """
    jx, jy, jz = J
    kxy, kz = drag
    scalars = np.array([mass, jx, jy, jz, cg[0], cg[1], kxy, kz, wind[0], wind[1], vz_scale, drag_height_m], float)
    terms = np.zeros((4, 3)) if aero is None else np.array([np.asarray(a, float) for a in aero])
    return _rigid_body_rows(_c(F), _c(tau), _c(R), _c(vel), _c(w), airframe.hub_rows, scalars, terms)


def _c(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float)


@njit(cache=True)
def _rigid_body_rows(F, tau, R, vel, w, hubs, scalars, aero):
    """`rigid_body`'s equations row by row, each sum and product in the order of the numpy expressions this
    replaced (rotor sums left to right, as numpy adds fewer than 8 terms; R^T v as einsum adds it), so the
    numbers are the same to the bit (tests/test_diagnosis_model.py).  hubs: (3, N) hub x, hub y, spin; scalars: mass, jxx, jyy, jzz, cg dx, dy,
    drag kxy, kz, wind fx, fy, vz scale, drag height; aero (4, 3): rate_damp, flap_damp, tv_drag, vel_drag_b."""
    mass, jx, jy, jz, dx, dy = scalars[0], scalars[1], scalars[2], scalars[3], scalars[4], scalars[5]
    kxy, kz, fx, fy, vz_scale, lever_m = scalars[6], scalars[7], scalars[8], scalars[9], scalars[10], scalars[11]
    n, N = F.shape
    f = np.empty((n, 3))
    wd = np.empty((n, 3))
    forces = kxy != 0.0 or kz != 0.0 or fx != 0.0 or fy != 0.0
    lever = lever_m != 0.0 and (kxy != 0.0 or kz != 0.0)
    terms = False
    for a in range(4):
        for b in range(3):
            terms = terms or aero[a, b] != 0.0
    for i in range(n):
        T = F[i, 0]
        mx = F[i, 0] * hubs[1, 0]
        my = F[i, 0] * hubs[0, 0]
        mz = tau[i, 0] * hubs[2, 0]
        for j in range(1, N):
            T += F[i, j]
            mx += F[i, j] * hubs[1, j]
            my += F[i, j] * hubs[0, j]
            mz += tau[i, j] * hubs[2, j]
        my = -my
        mz = -mz
        vx, vy, vz = vel[i, 0], vel[i, 1], vel[i, 2]
        f0 = f1 = f2 = 0.0
        if forces:          # (f_wind - D v_W) in B, over the mass
            a0, a1, a2 = fx - kxy * vx, fy - kxy * vy, -kz * vz / vz_scale
            f0 = (R[i, 0, 0] * a0 + R[i, 1, 0] * a1 + R[i, 2, 0] * a2) / mass
            f1 = (R[i, 0, 1] * a0 + R[i, 1, 1] * a1 + R[i, 2, 1] * a2) / mass
            f2 = (R[i, 0, 2] * a0 + R[i, 1, 2] * a1 + R[i, 2, 2] * a2) / mass
        f2 += T / mass
        mx = mx - dy * T
        my = my + dx * T
        if lever:           # the drag's moment about the CG: (-h F_By, h F_Bx, 0)
            a0, a1, a2 = -kxy * vx, -kxy * vy, -kz * vz / vz_scale
            b0 = R[i, 0, 0] * a0 + R[i, 1, 0] * a1 + R[i, 2, 0] * a2
            b1 = R[i, 0, 1] * a0 + R[i, 1, 1] * a1 + R[i, 2, 1] * a2
            mx = mx - lever_m * b1
            my = my + lever_m * b0
        w0, w1, w2 = w[i, 0], w[i, 1], w[i, 2]
        if terms:           # the discovered terms: moments on the rates, forces on the body velocity
            mx = mx + (aero[0, 0] + aero[1, 0] * T) * w0
            my = my + (aero[0, 1] + aero[1, 1] * T) * w1
            mz = mz + (aero[0, 2] + aero[1, 2] * T) * w2
            c2 = vz / vz_scale
            v0 = R[i, 0, 0] * vx + R[i, 1, 0] * vy + R[i, 2, 0] * c2
            v1 = R[i, 0, 1] * vx + R[i, 1, 1] * vy + R[i, 2, 1] * c2
            v2 = R[i, 0, 2] * vx + R[i, 1, 2] * vy + R[i, 2, 2] * c2
            f0 = f0 + (aero[2, 0] * T + aero[3, 0]) * v0 / mass
            f1 = f1 + (aero[2, 1] * T + aero[3, 1]) * v1 / mass
            f2 = f2 + (aero[2, 2] * T + aero[3, 2]) * v2 / mass
        f[i, 0], f[i, 1], f[i, 2] = f0, f1, f2
        wd[i, 0] = mx / jx + w1 * w2 * (jy - jz) / jx
        wd[i, 1] = my / jy + w0 * w2 * (jz - jx) / jy
        wd[i, 2] = mz / jz + w0 * w1 * (jx - jy) / jz
    return f, wd


LOWPASS_SPAN = 6.0    # time constants of a low-pass kept in its FIR kernel (e^-6: 0.25 %)


def lowpass_kernel(tau_s: float, dt: float) -> np.ndarray:
    """The IMU's first-order low-pass y_k = y_k-1 + a (x_k - y_k-1), a = 1 - exp(-dt/tau) (sim/sensors.py), as a
    centred correlation kernel for `kernels.apply_kernel` (causal: weights on the past only); [1] when tau = 0."""
    if tau_s <= 0.0:
        return np.ones(1)
    a = 1.0 - np.exp(-dt / tau_s)
    K = int(np.ceil(LOWPASS_SPAN * tau_s / dt))
    h = a * (1.0 - a) ** np.arange(K + 1)
    h /= h.sum()
    w = np.zeros(2 * K + 1)
    w[:K + 1] = h[::-1]
    return w


def _dilate(mask: np.ndarray, n: int) -> np.ndarray:
    return maximum_filter1d(mask.astype(np.uint8), size=2 * n + 1) > 0 if n > 0 else mask.copy()


class Model:
    """Residuals of the nominal-plus-effects model on one recording's signals (see module doc)."""

    def __init__(self, sig: Signals, cfg: SimConfig, st: DiagnosisSettings, vocab: Vocabulary, euler_lag: bool = False):
        self.sig, self.cfg, self.st, self.vocab = sig, cfg, st, vocab
        v = cfg.vehicle
        self.airframe = v.airframe
        self.g, self.rotor_h = v.gravity_m_s2, v.rotor_plane_height_m
        self.drag_height_m = v.drag_height_m
        self.v_ref = cfg.battery.v_reference_v
        self.sonar_mount = cfg.sensors.sonar.mount_offset_m
        self.nominal_delay = cfg.sensors.mocap.latency_s
        dt, segs = sig.dt, sig.grid.segments
        n = len(sig.t)

        # ------------------------------------------------------------ physics rows
        Wr = odd_window(st.filters.imu_window_s, dt)
        self.h_rot = sg_kernel(Wr, 1, dt)
        self.k_rot = matched_kernel(self.h_rot, 1, dt, dt)
        half = len(self.k_rot) // 2
        acc_s = smooth_segments(sig.acc, self.k_rot, segs)
        gyro_s = smooth_segments(sig.gyro, self.k_rot, segs)
        wdot = smooth_segments(sig.gyro, self.h_rot, segs)
        stride = max(1, int(round(1.0 / (st.filters.physics_rate_hz * dt))))
        settle = int(round(st.guards.settle_s / dt))
        rows = np.concatenate([np.arange(a + settle + half, b - half, stride) for a, b in segs]
                              or [np.zeros(0, int)]).astype(int)
        guard = int(round(st.guards.floor_guard_s / dt)) + half
        airborne = ~_dilate(sig.on_floor, guard)
        ok = airborne[rows] & np.all(np.isfinite(acc_s[rows]), axis=1) & np.all(np.isfinite(wdot[rows]), axis=1)
        if sig.mocap is not None:
            for d in DELAY_RANGE_S + (self.nominal_delay,):
                ok &= sig.mocap.at(sig.t[rows], d, [sig.mocap.pos[:, 2]])[1]
        self.p_rows = rows[ok]
        self.p_t = sig.t[self.p_rows]
        self.p_acc = acc_s[self.p_rows]
        self.p_gyro = gyro_s[self.p_rows]
        self.p_wdot = wdot[self.p_rows]
        self.p_V = sig.battery[self.p_rows] if sig.battery is not None else np.full(len(self.p_rows), self.v_ref)
        self.p_V = np.where(np.isfinite(self.p_V), self.p_V, self.v_ref)
        self._ones = np.ones(len(self.p_rows))
        self.bank = MotorBank(sig.pwm, segs, self.p_rows, self.k_rot, v.pwm_min, v.pwm_max, dt, euler_lag)
        self.bank_rot = self.bank
        imu = cfg.sensors.imu
        if not sig.pseudo_imu and (imu.gyro_lowpass_s > 0 or imu.accel_lowpass_s > 0):
            # the vehicle's declared IMU low-pass (sim/sensors.py; `qball calibrate` writes it): the model side
            # goes through the same filter as the measurement
            self.bank = MotorBank(sig.pwm, segs, self.p_rows, np.convolve(self.k_rot, lowpass_kernel(imu.accel_lowpass_s, dt)),
                                  v.pwm_min, v.pwm_max, dt, euler_lag)
            self.bank_rot = MotorBank(sig.pwm, segs, self.p_rows,
                                      np.convolve(self.k_rot, lowpass_kernel(imu.gyro_lowpass_s, dt)),
                                      v.pwm_min, v.pwm_max, dt, euler_lag)
        if sig.pseudo_imu and sig.mocap is not None:
            # without an IMU the "measured" specific force and rates went through the motion-capture
            # derivative filters too: the model is smoothed by those filters' matched kernels as well
            dtm = sig.mocap.dt
            Wc = 2 * int(round(sig.mocap.half_window_s / dtm)) + 1
            w1 = matched_kernel(sg_kernel(Wc, 1, dtm, order=2), 1, dtm, dt)
            w2 = matched_kernel(sg_kernel(Wc, 2, dtm, order=2), 2, dtm, dt)
            self.bank = MotorBank(sig.pwm, segs, self.p_rows, np.convolve(self.k_rot, w2), v.pwm_min, v.pwm_max,
                                  dt, euler_lag)
            self.bank_rot = MotorBank(sig.pwm, segs, self.p_rows, np.convolve(self.k_rot, w1), v.pwm_min,
                                      v.pwm_max, dt, euler_lag)
        self._pose_cache: OrderedDict = OrderedDict()
        # the fallback attitude without motion capture: level, heading from the magnetometer if any
        self.floor = sig.floor_level

        # ------------------------------------------------------------ consistency rows
        self.c_t = np.zeros(0)
        self.c_ok = np.zeros(0, bool)
        self.c_height_ok = np.zeros(0, bool)
        m = sig.mocap
        if m is not None and not sig.pseudo_imu:
            dtm = m.dt
            Wc = 2 * int(round(m.half_window_s / dtm)) + 1
            w1 = matched_kernel(sg_kernel(Wc, 1, dtm, order=2), 1, dtm, dt)
            w2 = matched_kernel(sg_kernel(Wc, 2, dtm, order=2), 2, dtm, dt)
            self.gyro_eq = smooth_segments(sig.gyro, w1, segs)
            self.acc_eq = smooth_segments(sig.acc, w2, segs)
            cstride = max(1, int(round(1.0 / (st.filters.consistency_rate_hz * dtm))))
            idx = np.flatnonzero(m.ok)
            idx = idx[::cstride] if len(idx) else idx
            # no comparison across a touch-down or lift-off (impacts; the floor stops the vehicle)
            trans = np.zeros(n, bool)
            trans[1:] = sig.on_floor[1:] != sig.on_floor[:-1]
            near = _dilate(trans, int(round((st.guards.floor_guard_s + m.half_window_s + 0.1) / dt)))
            ct = m.t[idx]
            okc = np.ones(len(idx), bool)
            for d in DELAY_RANGE_S + (self.nominal_delay,):
                tq = ct - d
                k = np.clip(np.searchsorted(sig.t, tq), 0, n - 1)
                okc &= ~near[k] & (tq >= sig.t[0]) & (tq <= sig.t[-1])
                g = self._grid_interp(self.gyro_eq, tq)
                a = self._grid_interp(self.acc_eq, tq)
                okc &= np.all(np.isfinite(g), axis=1) & np.all(np.isfinite(a), axis=1)
            idx, ct = idx[okc], ct[okc]
            self.c_idx, self.c_t = idx, ct
            self.c_rates = m.rates[idx]
            self.c_accW = m.acc[idx]
            self.c_ang = m.ang[idx]
            self.c_R = rotmat(m.ang[idx, 0], m.ang[idx, 1], m.ang[idx, 2])
            self.c_z = m.pos[idx, 2]
            self.c_tilt = np.cos(m.ang[idx, 0]) * np.cos(m.ang[idx, 1])
            self.c_ok = np.ones(len(idx), bool)
            if sig.sonar is not None:
                hk = np.ones(len(idx), bool)
                for d in DELAY_RANGE_S + (self.nominal_delay,):
                    hk &= np.isfinite(self._grid_interp(sig.sonar, ct - d))
                self.c_height_ok = hk
            else:
                self.c_height_ok = np.zeros(len(idx), bool)
            self._cons_cache: OrderedDict = OrderedDict()

        self.has = {"mocap": m is not None, "consistency": m is not None and len(self.c_t) > 0,
                    "battery": sig.battery is not None, "sonar": bool(self.c_height_ok.any()), "imu": not sig.pseudo_imu}
        # channel -> (group, valid mask)
        self.valid = {}
        for c in PHYSICS:
            self.valid[c] = np.ones(len(self.p_rows), bool)
        for c in CONSISTENCY:
            self.valid[c] = self.c_height_ok.copy() if c == "mocap_z_vs_sonar" else self.c_ok.copy()
        self.times = {c: (self.p_t if c in PHYSICS else self.c_t) for c in CHANNELS}
        # relative noise weights: the sonar's noise grows with height (model.md), the other sensors' does not
        self.weight = {c: np.ones(len(self.times[c])) for c in CHANNELS}
        if self.has["sonar"]:
            so = cfg.sensors.sonar
            h = np.nan_to_num(self._grid_interp(sig.sonar, self.c_t - self.nominal_delay), nan=0.0)
            s = so.noise_std_m + so.noise_growth_per_m * np.maximum(h, 0.0) + 0.3 * so.resolution_m
            w = 1.0 / s
            self.weight["mocap_z_vs_sonar"] = w / np.mean(w[self.c_height_ok])

    # ------------------------------------------------------------------------------------ helpers
    def _grid_interp(self, arr: np.ndarray, tq: np.ndarray) -> np.ndarray:
        """Linear interpolation of a grid signal (n,) or (n, k) at times tq; NaN where a neighbour is NaN."""
        t = self.sig.t
        j = np.clip(np.searchsorted(t, tq), 1, len(t) - 1)
        w = (tq - t[j - 1]) / (t[j] - t[j - 1])
        if arr.ndim == 2:
            w = w[:, None]
        out = (1 - w) * arr[j - 1] + w * arr[j]
        # across a time gap in the log, do not interpolate
        gap = (t[j] - t[j - 1]) > 1.5 * self.sig.dt
        out[gap] = np.nan
        return out

    def pose(self, delay_s: float):
        """Attitude R (n_p, 3, 3), velocity (n_p, 3) and mocap height (n_p,) at the physics rows."""
        key = float(delay_s)
        if key in self._pose_cache:
            return self._pose_cache[key]
        m = self.sig.mocap
        if m is None:
            n = len(self.p_rows)
            R = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
            out = (R, np.zeros((n, 3)), np.full(n, np.nan))
        else:
            (ang, vel, pos), _ = m.at(self.p_t, key, [m.ang, m.vel, m.pos])
            out = (rotmat(ang[:, 0], ang[:, 1], ang[:, 2]), vel, pos[:, 2])
        self._pose_cache[key] = out
        if len(self._pose_cache) > 16:
            self._pose_cache.popitem(last=False)
        return out

    def _imu_at_mocap(self, delay_s: float):
        key = float(delay_s)
        if key in self._cons_cache:
            return self._cons_cache[key]
        tq = self.c_t - key
        g = self._grid_interp(self.gyro_eq, tq)
        a = self._grid_interp(self.acc_eq, tq)
        s = self._grid_interp(self.sig.sonar, tq) if self.sig.sonar is not None else np.full(len(tq), np.nan)
        out = (np.nan_to_num(g), np.nan_to_num(a), np.nan_to_num(s))
        self._cons_cache[key] = out
        if len(self._cons_cache) > 16:
            self._cons_cache.popitem(last=False)
        return out

    def unpack(self, theta: np.ndarray) -> dict:
        vb = self.vocab
        return {name: theta[vb.slices[name]] for name in vb.effects}

    # ------------------------------------------------------------------------------------ model
    # every effect acts through the registry's model quantities (sim/effects/), as in the simulator
    def thrusts(self, q: Quantities, bank: MotorBank | None = None):
        """Rotor thrusts F (n_p, N), N, torques (n_p, N), N m, and total T (n_p,) at the physics rows."""
        af = self.airframe
        F0, tau0 = (bank or self.bank).loads(q.rotor_bandwidth_rad_s, q.idle, af.thrust_poly, af.torque_poly)
        n_exp, gain = q.battery_exponent, np.asarray(q.rotor_gain, float)
        if n_exp == 0.0 and q.ge_radius_m <= 0.0:     # battery and ground factors of 1: x * 1.0 is x exactly
            return _scaled_loads(F0, tau0, gain, self._ones, self._ones, False)
        bat = (self.p_V / self.v_ref) ** n_exp if n_exp != 0.0 else self._ones
        return _scaled_loads(F0, tau0, gain, bat, self.ground_factor(q), True)

    def height(self, q: Quantities) -> np.ndarray:
        """Height above the floor at the physics rows, m, from the motion capture corrected by scale/offset."""
        _, _, zm = self.pose(q.mocap_delay_s)
        floor = self.floor if self.floor is not None else q.mocap_offset_m
        z = (zm - floor) / q.mocap_scale
        return np.where(np.isfinite(z), z, 1.0)

    def ground_factor(self, q: Quantities) -> np.ndarray:
        if q.ge_radius_m <= 0.0:
            return np.ones(len(self.p_rows))
        return ground_effect_factor(self.height(q), q.ge_radius_m, self.rotor_h)

    def _rigid_body(self, q: Quantities, F, tau, R, vel):
        return rigid_body(F, tau, R, vel, self.p_gyro - q.gyro_bias_rad_s, q.mass_kg, q.inertia_kgm2,
                          self.airframe, q.cg_xy_m, (q.drag_xy, q.drag_z), q.force_xy_n, q.mocap_scale,
                          drag_height_m=self.drag_height_m, aero=(q.rate_damp, q.flap_damp, q.tv_drag, q.vel_drag_b))

    def physics(self, theta: np.ndarray, q: Quantities | None = None) -> dict[str, np.ndarray]:
        q = q if q is not None else self.vocab.quantities(theta)
        F, tau, _ = self.thrusts(q)
        R, vel, _ = self.pose(q.mocap_delay_s)
        f, wd = self._rigid_body(q, F, tau, R, vel)
        if self.bank_rot is not self.bank:
            F, tau, _ = self.thrusts(q, self.bank_rot)
            _, wd = self._rigid_body(q, F, tau, R, vel)
        r = self.p_acc - q.accel_bias_m_s2 - f
        a = self.p_wdot - wd
        return {"acc_x": r[:, 0], "acc_y": r[:, 1], "acc_z": r[:, 2],
                "ang_acc_x": a[:, 0], "ang_acc_y": a[:, 1], "ang_acc_z": a[:, 2]}

    def _mocap_specific_force(self, scale: float) -> np.ndarray:
        """The motion capture's acceleration (its z read with height scale `scale`) plus gravity, in B: cached
        per scale (every evaluation but the height scale's own Jacobian column has the same one)."""
        cache = self.__dict__.setdefault("_fb_cache", OrderedDict())
        key = float(scale)
        if key in cache:
            return cache[key]
        aw = self.c_accW / np.array([1.0, 1.0, scale])
        aw[:, 2] += self.g
        out = world_to_body(self.c_R, aw)
        cache[key] = out
        if len(cache) > 16:
            cache.popitem(last=False)
        return out

    def consistency(self, theta: np.ndarray, q: Quantities | None = None) -> dict[str, np.ndarray]:
        q = q if q is not None else self.vocab.quantities(theta)
        g, a, son = self._imu_at_mocap(q.mocap_delay_s)
        out = {}
        rg = g - q.gyro_bias_rad_s - self.c_rates
        scale, offset = q.mocap_scale, q.mocap_offset_m
        ra = a - q.accel_bias_m_s2 - self._mocap_specific_force(scale)
        for i, ax in enumerate("xyz"):
            out[f"gyro_vs_mocap_{ax}"] = rg[:, i]
            out[f"acc_vs_mocap_{ax}"] = ra[:, i]
        h_son = son * self.c_tilt - self.sonar_mount
        out["mocap_z_vs_sonar"] = self.c_z - (scale * h_son + offset)
        return out

    def weighted(self, res: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Residuals times their relative noise weight (what fits and noise scales use)."""
        return {c: r * self.weight[c] for c, r in res.items()}

    def residuals(self, theta: np.ndarray, channels=CHANNELS) -> dict[str, np.ndarray]:
        """Residual (measured minus model) of each requested channel on all its rows (use self.valid)."""
        out = {}
        phys = any(c in PHYSICS for c in channels) and len(self.p_rows)
        cons = any(c in CONSISTENCY for c in channels) and len(self.c_t)
        q = self.vocab.quantities(theta) if (phys or cons) else None     # once for both groups
        if phys:
            out.update(self.physics(theta, q))
        if cons:
            out.update(self.consistency(theta, q))
        return {c: out[c] for c in channels if c in out}
