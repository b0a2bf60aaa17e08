"""Short-horizon replays: the recorded PWM flown open loop through `sim.dynamics` from measured states.

From a start time the state is taken from the measurements (motion-capture
position, velocity and attitude, corrected for the fitted delay and height
scale; gyro rates minus the fitted bias; motor states from the PWM through the
fitted lag; battery energy from the voltage), then the canonical simulator
(`sim.dynamics.simulate`, RK4 at the log rate) is driven by the recorded PWM
for `horizon_s`.  The attitude and velocity it ends at are compared with the
measured ones.  This is the "re-simulate with the fitted effects" check: the
same simulator code that flies the missions, with the fitted effects switched
on through `canonical.apply_effects`.  Held-out: each start uses the
parameters of the fold that did not see its block.

The vehicle's trim at the start (`Replay.trim_window_s` > 0): a moment the model lacks and that changes over
seconds (on the real Crazyflie: below 0.6 Hz the commands carry 3-14 times the moment the gyro shows, it moves by
1-4 rad/s^2 between flights and decays over the first seconds after take-off) is a state of the vehicle at the
start like its rates: the closed loop holds it and the recorded commands carry it.  It is taken as the mean
roll/pitch angular-acceleration residual of the model (measured minus model, rad/s^2) over the window before the
start, never after it, times the inertia, and flown as the CG offset that gives that moment at the start's
thrust (M = (-dy T, dx T, 0): sim.dynamics), constant over the horizon.  The replay stays open loop over the
horizon; what it no longer needs is a model of the slow moment.  Reported beside the plain replay, never
instead of it (`with_trim`): a constant moment a finding explains (a weak rotor) is a trim too.

The trim's drift over the horizon (`Replay.loop_time_constant_s` > 0, `with_trim_drift`): the vehicle flies in
closed loop, and below its attitude loop's bandwidth the controller cancels a disturbance moment D(t) the model
lacks, so the recorded commands carry -D there and the vehicle does not rotate (on the real Crazyflie the gain from
the model's angular acceleration to the gyro's falls from about 1 at 1-2 Hz to 0.05-0.15 at 0.25-0.5 Hz, with a
coherence below 0.5).  An open-loop replay of those commands must fly D with them: the trim is a state that drifts
against the rotors' roll/pitch moment low-passed by the loop, D(t) = D(t0) - (S(t) - S(t0)), S = LP_tau(M_rotors),
tau the loop's time constant.  S is a causal filter of the rotors' moment (the motor states from the recorded PWM
through the fitted lag, the same states the replay flies): warmed up on the commands before the start, driven over
the horizon by the replay's own input; D(t0) is the trim of that model over the window before the start (the plain
trim plus the window's mean of S - S(t0)).  Flown as a CG offset per step, like the trim.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from sim import layout as L
from sim.config import SimConfig
from sim.diagnosis.canonical import apply_effects
from sim.diagnosis.effects import Vocabulary
from sim.diagnosis.kernels import first_order_filter, smooth_segments
from sim.diagnosis.model import Model, _dilate
from sim.diagnosis.settings import Replay
from sim.dynamics import derivatives, rotor_thrust, simulate, thrust_scale
from sim.dynamics import ground_effect_factor as dyn_ground_factor
from sim.rotation import euler_from_quat, quat_from_euler
from sim.vehicle import vehicle_params



def effect_dict(vocab: Vocabulary, theta: np.ndarray, effects) -> dict:
    return {e: vocab.get(theta, e) for e in effects}


def _params(cfg: SimConfig, vocab: Vocabulary, theta: np.ndarray, effects) -> np.ndarray:
    """The simulator's true parameters with the fitted physics effects (the sensor effects are applied to the
    measured start states and the comparison instead)."""
    phys = {e: v for e, v in effect_dict(vocab, theta, effects).items() if vocab[e].kind == "physics"}
    return vehicle_params(apply_effects(cfg, phys, "replay") if phys else cfg)


def replay_starts(model: Model, st: Replay) -> np.ndarray:
    """Grid indices of replay starts: every `every_s`, airborne over the horizon, inside one segment."""
    sig = model.sig
    n = int(round(st.horizon_s / sig.dt))
    guard = int(round(model.st.guards.floor_guard_s / sig.dt))
    air = ~_dilate(sig.on_floor, guard)
    every = max(1, int(round(st.every_s / sig.dt)))
    out = []
    for a, b in sig.grid.segments:
        settle = int(round(model.st.guards.settle_s / sig.dt))
        for k in range(a + settle, b - n - 1, every):
            if air[k:k + n + 1].all():
                out.append(k)
    return np.array(out, int)


def trim_rows(model: Model, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The model's roll and pitch angular-acceleration residuals (measured minus model, rad/s^2; (n_p, 2)) and its
    total thrust (N, (n_p,)) at the physics rows, for `start_trim`."""
    res = model.residuals(theta, ("ang_acc_x", "ang_acc_y"))
    _, _, T = model.thrusts(model.vocab.quantities(theta))
    return np.column_stack([res["ang_acc_x"], res["ang_acc_y"]]), T


def start_trim(model: Model, rows, t0: float, window_s: float, inertia) -> tuple[float, float] | None:
    """The CG offset (dx, dy), m, that flies the vehicle's trim at t0: the mean roll and pitch angular-acceleration
    residual over the physics rows in [t0 - window_s, t0) (never after t0) times the inertia (kg m^2), divided
    by the model's mean thrust there (Mx = -dy T, My = dx T, sim.dynamics).  None without rows in the window."""
    res, T = rows
    w = (model.p_t >= t0 - window_s) & (model.p_t < t0)
    if not w.any():
        return None
    Tm = float(np.mean(T[w]))
    if not Tm > 0.0:
        return None
    mx, my = np.mean(res[w], axis=0) * np.asarray(inertia[:2], float)
    return float(my) / Tm, -float(mx) / Tm


LOOP_WARMUP_SPAN = 6.0    # time constants of commands before the window that warm up the loop's low-pass (e^-6)


def modelled_moment(x: np.ndarray, u: np.ndarray, f_ext: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The model's roll/pitch moment, N m (2,), at state x and commands u: J times sim.dynamics' angular
    acceleration (the rotors about the CG, the drag's moment, the gyroscopic terms: all the model has)."""
    return modelled_moments(x[None, :], u[None, :], f_ext, p)[0]


@njit(cache=True)
def modelled_moments(X: np.ndarray, U: np.ndarray, f_ext: np.ndarray, p: np.ndarray) -> np.ndarray:
    """`modelled_moment` of each row of states X (n, NX) and commands U (n, N): (n, 2), N m."""
    out = np.empty((X.shape[0], 2))
    xd = np.zeros(X.shape[1])
    for i in range(X.shape[0]):
        xd[:] = 0.0
        derivatives(X[i], U[i], f_ext, p, xd)
        out[i, 0] = xd[L.P] * p[L.JXX]
        out[i, 1] = xd[L.Q] * p[L.JYY]
    return out


def fly_with_drift(x: np.ndarray, u: np.ndarray, f_ext: np.ndarray, p: np.ndarray, pt: np.ndarray, dt: float,
                   pre_m: np.ndarray, pre_r: np.ndarray, window_rows: int, tau_s: float,
                   min_rows: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The replay with the trim drifting against the loop (module doc); returns the end state and the loop's
    share per axis (2,).

    p: the model's parameters (the low-pass follows its moment); pt: p with the plain start trim's CG offset;
    pre_m, pre_r: the model's roll/pitch moment M and the residual moment J w_dot - M (N m, (n, 2)) of the rows
    before the start, oldest first (the filter's warm-up, the share's regression and the trim window, the last
    window_rows of them).  The share c of the low-passed moment that the loop cancels is regressed on those rows:
    the low-passed residual moment LP(J w_dot - M) against LP(M), c = -cov / var, held to [0, 1] (0: a model that
    explains the rotation has no drift to fly; also 0 with fewer than min_rows rows after the warm-up: no
    evidence, no drift).  The moments are flown as CG offsets of moment / thrust."""
    a = np.exp(-dt / tau_s)
    S = None
    hs = hr = np.zeros((0, 2))
    if len(pre_m):
        hs, hr = _low_pass(pre_m, a), _low_pass(pre_r, a)
        S = hs[-1]
    M = modelled_moment(x, u[0], f_ext, p)
    S = M if S is None else a * S + (1.0 - a) * M
    S0 = S
    c = np.zeros(2)
    warm = int(np.ceil(LOOP_WARMUP_SPAN * tau_s / dt))
    if len(hs) - warm >= max(min_rows, 3):
        Hs, Hr = hs[warm:], hr[warm:]
        ds, dr = Hs - Hs.mean(axis=0), Hr - Hr.mean(axis=0)
        var = (ds * ds).sum(axis=0)
        c = np.clip(np.where(var > 0.0, -(ds * dr).sum(axis=0) / np.where(var > 0.0, var, 1.0), 0.0), 0.0, 1.0)
    win = hs[-window_rows:] if window_rows > 0 and len(hs) else S0[None, :]
    D0 = c * (win - S0).mean(axis=0)     # the start trim of the drifting model minus the plain trim (N m)
    cont = [np.ascontiguousarray(v, dtype=float) for v in (u, S, S0, D0, c)]     # one compiled layout
    return _fly_drifting(x.copy(), cont[0], f_ext, p, pt, dt, a, *cont[1:]), c


@njit(cache=True)
def _fly_drifting(xd, u, f_ext, p, pt, dt, a, S, S0, D0, c):
    """`fly_with_drift`'s horizon, one RK4 step per command row with the trim's CG offset of that step."""
    xdot = np.zeros(xd.shape[0])
    S = S.copy()
    for j in range(u.shape[0]):
        if j > 0:
            xdot[:] = 0.0
            derivatives(xd, u[j], f_ext, p, xdot)
            S[0] = a * S[0] + (1.0 - a) * (xdot[L.P] * p[L.JXX])
            S[1] = a * S[1] + (1.0 - a) * (xdot[L.Q] * p[L.JYY])
        Dx, Dy = D0[0] - c[0] * (S[0] - S0[0]), D0[1] - c[1] * (S[1] - S0[1])     # D = D0 - c (S - S0)
        T = _thrust(xd, p)
        pj = pt.copy()
        if T > 0.0:
            pj[L.CG_DX] += Dy / T
            pj[L.CG_DY] -= Dx / T
        xd = simulate(xd, u[j:j + 1], f_ext, pj, dt, L.RK4)[-1].copy()
    return xd


def _low_pass(x: np.ndarray, a: float) -> np.ndarray:
    """Each column of x (n, k) through the first-order low-pass y[n] = a y[n-1] + (1 - a) x[n], started at rest on
    x[0] (scipy's lfilter([1 - a], [1, -a], x, zi=a x[0]) bit for bit, without importing scipy.signal)."""
    return np.column_stack([first_order_filter(1.0 - a, 0.0, -a, np.ascontiguousarray(x[:, j]), a * x[0, j])
                            for j in range(x.shape[1])])


@njit(cache=True)
def _thrust(x: np.ndarray, p: np.ndarray) -> float:
    """Total thrust at state x, N, with the battery and ground factors, as sim.dynamics (the CG offset's lever)."""
    s = thrust_scale(x, p) * dyn_ground_factor(x[L.Z], p)
    total = 0.0
    for i in range(int(p[L.NROT])):
        v = x[L.V1 + i]
        total += rotor_thrust(i, 0.0 if 0.0 > v else v, p)
    return total * s


def _end_errors(xe: np.ndarray, ang_end: np.ndarray) -> tuple[float, float]:
    """Roll/pitch (hypot) and yaw errors, deg, of a replay's end state against the measured attitude."""
    phi, th, psi = euler_from_quat(xe[L.Q0], xe[L.Q1], xe[L.Q2], xe[L.Q3])
    dyaw = np.angle(np.exp(1j * (psi - ang_end[2])))
    return float(np.degrees(np.hypot(phi - ang_end[0], th - ang_end[1]))), float(np.degrees(abs(dyaw)))


def _states_at(model: Model, q, v, gyro_s: np.ndarray, ks: np.ndarray, pos, vw, ang) -> np.ndarray:
    """The measured states (len(ks), NX) at grid rows ks (motion capture pos, vw, ang (len(ks), 3) read at them with
    the fitted delay): position, velocity and attitude from the motion capture (height scale and offset
    corrected), rates from the gyro minus its bias, motor states from the PWM through the fitted lag, battery
    energy from the voltage."""
    sig, cfg = model.sig, model.cfg
    scale, offset = q.mocap_scale, q.mocap_offset_m
    floor = sig.floor_level if sig.floor_level is not None else offset
    X = np.zeros((len(ks), L.NX))
    X[:, L.X], X[:, L.Y], X[:, L.Z] = pos[:, 0], pos[:, 1], (pos[:, 2] - floor) / scale
    X[:, L.VX], X[:, L.VY], X[:, L.VZ] = vw[:, 0], vw[:, 1], vw[:, 2] / scale
    X[:, L.Q0:L.Q3 + 1] = _quaternions(np.ascontiguousarray(ang, dtype=float))
    X[:, L.P:L.R + 1] = gyro_s[ks] - q.gyro_bias_rad_s
    for i in range(len(v)):
        X[:, L.V1 + i] = v[i][ks]
    if sig.battery is not None:
        bat = cfg.battery
        V = sig.battery[ks]
        live = np.isfinite(V)
        frac = (bat.v_full_v - V[live]) / (bat.v_full_v - bat.v_empty_v)
        X[live, L.E] = np.clip(frac, 0.0, 1.0) * bat.energy_j
    return X


@njit(cache=True)
def _quaternions(ang: np.ndarray) -> np.ndarray:
    out = np.empty((ang.shape[0], 4))
    for i in range(ang.shape[0]):
        out[i] = quat_from_euler(ang[i, 0], ang[i, 1], ang[i, 2])
    return out


def _loop_rows(model: Model, q, v, gyro_s: np.ndarray, wdot: np.ndarray, f_ext: np.ndarray,
               p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The measured grid rows a start's drifting trim may use (airborne, with motion capture and gyro; the
    derivative's window clear of the floor), ascending, with the model's roll/pitch moment M at each row's
    measured state and commands and the residual moment J w_dot - M (N m, (n, 2) each).  A start at k takes the
    rows of its segment before k - half the derivative's window (data before the start only)."""
    sig, m = model.sig, model.sig.mocap
    half = len(model.h_rot) // 2
    air = ~_dilate(sig.on_floor, int(round(model.st.guards.floor_guard_s / sig.dt)) + half)
    ks = np.flatnonzero(air & np.all(np.isfinite(gyro_s), axis=1) & np.all(np.isfinite(wdot[:, :2]), axis=1))
    (pos, vw, ang), ok = m.at(sig.t[ks], q.mocap_delay_s, [m.pos, m.vel, m.ang])
    ks, pos, vw, ang = ks[ok], pos[ok], vw[ok], ang[ok]
    M = modelled_moments(_states_at(model, q, v, gyro_s, ks, pos, vw, ang), np.ascontiguousarray(sig.pwm[ks], float),
                         f_ext, p)
    return ks.astype(int), M, np.array([p[L.JXX], p[L.JYY]]) * wdot[ks, :2] - M


def _pre_start(model: Model, loop_rows, k: int, rows: int) -> tuple[np.ndarray, np.ndarray]:
    """The moments (M, J w_dot - M) of the loop rows in [k - rows, k - half) inside k's segment, oldest first;
    rows 0: from the segment's start (the whole airborne flight so far)."""
    sig = model.sig
    seg = next((a for a, b in sig.grid.segments if a <= k < b), k)
    ks, mm, rr = loop_rows
    lo = max(seg, k - rows) if rows > 0 else seg
    sel = (ks >= lo) & (ks < k - len(model.h_rot) // 2)
    return mm[sel], rr[sel]


def run_replays(model: Model, vocab: Vocabulary, theta_for_start, effects, st: Replay) -> dict:
    """Attitude (deg) and velocity (m/s) errors at the horizon; theta_for_start(t) gives each start's parameters."""
    sig, cfg = model.sig, model.cfg
    if sig.mocap is None:
        return {}
    n = int(round(st.horizon_s / sig.dt))
    starts = replay_starts(model, st)
    if not len(starts):
        return {}
    gyro_s = smooth_segments(sig.gyro, model.k_rot, sig.grid.segments)
    m = sig.mocap
    cache: dict = {}
    loop_rows: dict = {}               # per parameter set, the rows the drifting trim may use (made on first use)
    att, vel, yaw, t_used, att_trim, att_drift = [], [], [], [], [], []
    drift = st.loop_time_constant_s > 0.0 and st.trim_window_s > 0.0
    w_rows = int(round(st.trim_window_s / sig.dt))
    pre_rows = max(w_rows, int(round(st.loop_gain_window_s / sig.dt))) + int(
        np.ceil(LOOP_WARMUP_SPAN * st.loop_time_constant_s / sig.dt)) if st.loop_gain_window_s > 0.0 else 0
    min_rows = int(round(st.loop_gain_min_evidence_s / sig.dt))
    wdot = smooth_segments(sig.gyro, model.h_rot, sig.grid.segments) if drift else None
    shares = []
    for k in starts:
        theta = theta_for_start(sig.t[k])
        key = theta.tobytes()
        if key not in cache:
            q = vocab.quantities(theta)
            cache[key] = (_params(cfg, vocab, theta, effects), q,
                          [model.bank.raw(i, q.rotor_bandwidth_rad_s[i], q.idle) for i in range(cfg.vehicle.n_rotors)],
                          trim_rows(model, theta) if st.trim_window_s > 0.0 else None)
        p, q, v, rows = cache[key]
        delay = q.mocap_delay_s
        scale, offset = q.mocap_scale, q.mocap_offset_m
        (pos, vw, ang), ok = m.at(sig.t[[k, k + n]], delay, [m.pos, m.vel, m.ang])
        if not ok.all() or not np.all(np.isfinite(gyro_s[k])):
            continue
        x = _states_at(model, q, v, gyro_s, np.array([k]), pos[:1], vw[:1], ang[:1])[0]
        f_ext = np.array([q.force_xy_n[0], q.force_xy_n[1], 0.0])
        u = np.ascontiguousarray(sig.pwm[k:k + n])
        xe = simulate(x.copy(), u, f_ext, p, sig.dt, L.RK4)[-1]
        a, y = _end_errors(xe, ang[1])
        att.append(a)
        yaw.append(y)
        vel.append(float(np.linalg.norm(xe[L.VX:L.VZ + 1] - vw[1] / np.array([1.0, 1.0, scale]))))
        cg = start_trim(model, rows, sig.t[k], st.trim_window_s, p[[L.JXX, L.JYY]]) if rows is not None else None
        if cg is not None:
            pt = p.copy()
            pt[L.CG_DX] += cg[0]
            pt[L.CG_DY] += cg[1]
            att_trim.append(_end_errors(simulate(x.copy(), u, f_ext, pt, sig.dt, L.RK4)[-1], ang[1])[0])
            if drift:
                if key not in loop_rows:
                    loop_rows[key] = _loop_rows(model, q, v, gyro_s, wdot, f_ext, p)
                pre_m, pre_r = _pre_start(model, loop_rows[key], k, pre_rows)
                xd, c = fly_with_drift(x, u, f_ext, p, pt, sig.dt, pre_m, pre_r, w_rows, st.loop_time_constant_s,
                                       min_rows)
                shares.append(c)
                att_drift.append(_end_errors(xd, ang[1])[0])
        t_used.append(sig.t[k])
    if not att:
        return {}
    att, vel, yaw = np.array(att), np.array(vel), np.array(yaw)
    trim = {"with_trim": {"window_s": st.trim_window_s, "replays": len(att_trim),
                          "attitude_rmse_deg": float(np.sqrt(np.mean(np.square(att_trim))))}} if att_trim else {}
    if att_drift:
        trim["with_trim_drift"] = {"window_s": st.trim_window_s, "loop_time_constant_s": st.loop_time_constant_s,
                                   "replays": len(att_drift),
                                   "loop_share_mean": np.mean(shares, axis=0).round(3).tolist(),
                                   "attitude_rmse_deg": float(np.sqrt(np.mean(np.square(att_drift))))}
    return {"horizon_s": st.horizon_s, "replays": len(att),
            "attitude_rmse_deg": float(np.sqrt(np.mean(att ** 2))),
            "yaw_rmse_deg": float(np.sqrt(np.mean(yaw ** 2))),
            "velocity_rmse_m_s": float(np.sqrt(np.mean(vel ** 2))), **trim,
            "_t": np.array(t_used), "_attitude_deg": att, "_velocity_m_s": vel,
            **({"_attitude_trim_deg": np.array(att_trim)} if att_trim else {}),
            **({"_attitude_drift_deg": np.array(att_drift)} if att_drift else {})}
