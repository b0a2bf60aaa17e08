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
"""
from __future__ import annotations

import numpy as np

from sim import layout as L
from sim.config import SimConfig
from sim.diagnosis.canonical import apply_effects
from sim.diagnosis.effects import Vocabulary
from sim.diagnosis.kernels import smooth_segments
from sim.diagnosis.model import Model, _dilate
from sim.diagnosis.settings import Replay
from sim.dynamics import simulate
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


def _end_errors(xe: np.ndarray, ang_end: np.ndarray) -> tuple[float, float]:
    """Roll/pitch (hypot) and yaw errors, deg, of a replay's end state against the measured attitude."""
    phi, th, psi = euler_from_quat(xe[L.Q0], xe[L.Q1], xe[L.Q2], xe[L.Q3])
    dyaw = np.angle(np.exp(1j * (psi - ang_end[2])))
    return float(np.degrees(np.hypot(phi - ang_end[0], th - ang_end[1]))), float(np.degrees(abs(dyaw)))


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
    att, vel, yaw, t_used, att_trim = [], [], [], [], []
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
        floor = sig.floor_level if sig.floor_level is not None else offset
        x = np.zeros(L.NX)
        x[L.X], x[L.Y], x[L.Z] = pos[0, 0], pos[0, 1], (pos[0, 2] - floor) / scale
        x[L.VX], x[L.VY], x[L.VZ] = vw[0, 0], vw[0, 1], vw[0, 2] / scale
        x[L.Q0:L.Q3 + 1] = quat_from_euler(ang[0, 0], ang[0, 1], ang[0, 2])
        x[L.P:L.R + 1] = gyro_s[k] - q.gyro_bias_rad_s
        for i in range(len(v)):
            x[L.V1 + i] = v[i][k]
        if sig.battery is not None and np.isfinite(sig.battery[k]):
            bat = cfg.battery
            frac = (bat.v_full_v - sig.battery[k]) / (bat.v_full_v - bat.v_empty_v)
            x[L.E] = np.clip(frac, 0.0, 1.0) * bat.energy_j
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
        t_used.append(sig.t[k])
    if not att:
        return {}
    att, vel, yaw = np.array(att), np.array(vel), np.array(yaw)
    trim = {"with_trim": {"window_s": st.trim_window_s, "replays": len(att_trim),
                          "attitude_rmse_deg": float(np.sqrt(np.mean(np.square(att_trim))))}} if att_trim else {}
    return {"horizon_s": st.horizon_s, "replays": len(att),
            "attitude_rmse_deg": float(np.sqrt(np.mean(att ** 2))),
            "yaw_rmse_deg": float(np.sqrt(np.mean(yaw ** 2))),
            "velocity_rmse_m_s": float(np.sqrt(np.mean(vel ** 2))), **trim,
            "_t": np.array(t_used), "_attitude_deg": att, "_velocity_m_s": vel}
