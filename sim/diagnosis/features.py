"""The discovery stage's feature library: physical quantities at the physics rows, each with its reading.

Every feature is declared once here: its name (diagnosis.md's `discovered`
contract: `rate_x`, `vel_bx`, `thrust_3`, `cmd_3`, `cmd_rate_3`,
`thrust_total`, `height`, `vbat`, `a*b` for products, and the sensor operators
`ang_jerk_x` / `jerk_bx`), its unit, how it is computed from the model, and,
for the residual signals where it has one, its physical reading in words with
a plausible coefficient range.  The ranges are *normalised* by the vehicle's
own inertia, mass or weight (`Reading.normaliser`), so one range holds for the
1.4 kg Qball-X4 and the 30 g Crazyflie.

A residual r = measured - model.  With the nominal model otherwise right:
  * a moment -k omega_a on axis a leaves r(ang_acc_a) = -(k/J_a) rate_a            (rate damping);
  * a moment -k_f T omega_a leaves r = -(k_f/J_a) rate_a*thrust_total               (rotor flapping);
  * an in-plane rotor force -k T v_b leaves r(acc_a) = -(k/m) thrust_total*vel_ba  (rotor drag);
  * a sensor behind a first-order low-pass tau reads y(t) ~ x(t) - tau dx/dt, so the residual of the
    derivative it feeds is -tau d/dt(model): r(ang_acc_a) = -tau ang_jerk_a (gyro), r(acc_a) = -tau jerk_ba
    (accelerometer); tau < 0 is a sensor ahead of the commands.
Features whose reading is a vocabulary effect's (a rotor's thrust, the height, the battery) are marked
`vocabulary`: they may be found, but never take precedence over the vocabulary effect they duplicate.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

AXES = "xyz"
AXIS_WORD = {"x": "roll", "y": "pitch", "z": "yaw"}


@dataclass(frozen=True)
class Reading:
    """What a feature means on one residual signal, and the plausible size of its coefficient."""

    words: str                    # "{axis}" is the signal's axis word
    plausible: tuple[float, float]   # of coefficient * normaliser
    normaliser: str               # one | inertia | mass | weight | sensitivity
    unit: str                     # of the physical coefficient (coefficient * physical scale)
    physical: str                 # inertia | mass | lag | fraction: how the physical value follows
    kind: str = "term"            # term | sensor_lag
    vocabulary: bool = False      # the reading is a vocabulary effect's (never takes precedence over it)


# (feature family, signal family) -> reading; the family of rate_x on ang_acc_x is ("rate", "same")
READINGS: dict[tuple[str, str], Reading] = {
    ("rate", "ang_same"): Reading("a {axis} moment opposing the {axis} rate: aerodynamic rate damping "
                                  "(rotor flapping / rotor drag)", (-20.0, -0.05), "one", "N m s/rad", "inertia"),
    ("rate*thrust_total", "ang_same"): Reading("a {axis} moment opposing the {axis} rate that grows with thrust: "
                                               "rotor flapping", (-20.0, -0.05), "weight", "N m s/rad per N",
                                               "inertia"),
    ("thrust_total*vel_b", "acc_same"): Reading("a force against the body velocity that grows with thrust: "
                                                "rotor drag (induced drag, blade flapping)", (-3.0, -0.02), "weight",
                                                "N per N of thrust per m/s", "mass"),
    ("vel_b", "acc_same"): Reading("a force against the body-frame velocity: airframe drag", (-3.0, -0.02), "one",
                                   "N s/m", "mass"),
    ("ang_jerk", "ang_same"): Reading("the gyro lags the commands (an onboard low-pass or delay)", (-0.1, 0.1),
                                      "one", "s", "lag", kind="sensor_lag"),
    ("jerk_b", "acc_same"): Reading("the accelerometer lags the commands (an onboard low-pass or delay)",
                                    (-0.1, 0.1), "one", "s", "lag", kind="sensor_lag"),

    ("thrust_i", "any"): Reading("a {axis} term proportional to rotor {rotor}'s thrust: its thrust, arm or reaction "
                                 "torque differs from the file's", (-0.5, 0.5), "sensitivity", "of nominal",
                                 "fraction", vocabulary=True),
    ("height", "acc_z"): Reading("thrust that changes with height (ground effect, a height-dependent inflow)",
                                 (-0.5, 0.5), "g", "g per m", "fraction", vocabulary=True),
    ("vbat", "acc_z"): Reading("thrust that changes with the battery voltage", (-0.5, 0.5), "g", "g per V",
                               "fraction", vocabulary=True),
}


def family(feature: str, signal: str) -> tuple[str, str]:
    """(feature family, signal family) of a feature on a signal, the key of READINGS."""
    a = signal[-1]
    same = {f"rate_{a}": ("rate", "ang_same"), f"rate_{a}*thrust_total": ("rate*thrust_total", "ang_same"),
            f"ang_jerk_{a}": ("ang_jerk", "ang_same"), f"thrust_total*vel_b{a}": ("thrust_total*vel_b", "acc_same"),
            f"vel_b{a}": ("vel_b", "acc_same"), f"jerk_b{a}": ("jerk_b", "acc_same")}
    if feature in same:
        fam, sf = same[feature]
        return (fam, sf) if signal.startswith("ang_acc_") == sf.startswith("ang") else (feature, "none")
    if feature.startswith("thrust_") and feature[7:].isdigit():
        return "thrust_i", "any"
    if feature in ("height", "vbat"):
        return feature, signal
    return feature, "none"


def reading_of(feature: str, signal: str) -> Reading | None:
    return READINGS.get(family(feature, signal))


@dataclass
class Library:
    """Feature columns at the physics rows: names, matrix (n_rows, n_features), units, and nominal sensitivities."""

    names: list[str]
    X: np.ndarray
    units: dict[str, str]
    ok: np.ndarray                 # rows where every feature is defined (no gap in the derivative operators)
    sensitivity: dict[tuple[str, str], float]   # (signal, thrust_i) -> d signal / d thrust_i of the nominal model
    model_grid: dict = field(default_factory=dict)   # the model's ang_acc (n, 3) and acc_z (n,) on the log grid

    def columns(self, names: list[str]) -> np.ndarray:
        idx = [self.names.index(n) for n in names]
        return self.X[:, idx]


def candidates(lib: Library, signal: str) -> list[str]:
    """The library's features offered to one signal's regression (the other group's sensor operator is not)."""
    ang = signal.startswith("ang_acc_")
    return [n for n in lib.names if not (n.startswith("jerk_b") and ang) and not (n.startswith("ang_jerk") and not ang)]


def _time_derivative(y: np.ndarray, t: np.ndarray, max_step: float) -> tuple[np.ndarray, np.ndarray]:
    """dy/dt on irregular rows (central differences), and the rows whose neighbours are within max_step."""
    n = len(t)
    d = np.zeros_like(y)
    ok = np.zeros(n, bool)
    if n < 3:
        return d, ok
    dt_f = t[2:] - t[1:-1]
    dt_b = t[1:-1] - t[:-2]
    good = (dt_f <= max_step) & (dt_b <= max_step)
    d[1:-1] = (y[2:] - y[:-2]) / (t[2:] - t[:-2])[:, None] if y.ndim == 2 else (y[2:] - y[:-2]) / (t[2:] - t[:-2])
    ok[1:-1] = good
    return d, ok


def _model_jerk(model, q, f: np.ndarray, step: float):
    """d/dt of the model's angular acceleration and specific force at the physics rows (rad/s^3, m/s^3).

    The rotor loads move through the motor lag, dF_i/dt = F_i'(v_i) omega_i (c_i - v_i) on the log grid, exactly
    (before the matched smoothing, which is linear and applied after); the angular acceleration's rate is
    their moments over the inertia, the vertical specific force's their sum over the mass.  The horizontal
    specific force (drag, wind) is differentiated across the rows.
    """
    from sim.diagnosis.kernels import apply_kernel

    af, bank, sig = model.airframe, model.bank, model.sig
    n = af.n
    P = np.polynomial.polynomial
    rows = len(model.p_rows)
    n_grid = len(sig.t)
    c = np.maximum(np.clip(sig.pwm, model.cfg.vehicle.pwm_min, model.cfg.vehicle.pwm_max) - q.idle, 0.0)
    grid = {k: np.zeros((n_grid, n)) for k in ("F", "tau", "dF", "dtau")}
    for i in range(n):
        w = q.rotor_bandwidth_rad_s[i]
        v = bank.raw(i, w, q.idle)
        vdot = w * (c[:, i] - v)
        for k, poly in (("F", af.thrust_poly[i]), ("tau", af.torque_poly[i])):
            grid[k][:, i] = apply_kernel(P.polyval(v, poly), bank.kernel)
            grid["d" + k][:, i] = apply_kernel(P.polyval(v, P.polyder(poly)) * vdot, bank.kernel)
    J = q.inertia_kgm2
    out = []
    for kF, kt in (("F", "tau"), ("dF", "dtau")):
        F_, t_ = grid[kF] * q.rotor_gain, grid[kt] * q.rotor_gain
        _, Mx, My, Mz = np.moveaxis(af.wrench(F_, t_), -1, 0)
        T_ = F_.sum(axis=1)
        out.append((np.column_stack([(Mx - q.cg_xy_m[1] * T_) / J[0], (My + q.cg_xy_m[0] * T_) / J[1], Mz / J[2]]),
                    T_ / q.mass_kg))
    lin, ok = _time_derivative(f, model.p_t, step)
    lin[:, 2] = out[1][1][model.p_rows]
    # on the whole log grid, for the low-pass refinement: the model's angular acceleration and thrust / mass
    model_grid = {"ang_acc": out[0][0], "acc_z": out[0][1]}
    return out[1][0][model.p_rows], lin, np.ones(rows, bool), ok, model_grid


def build_library(model, theta: np.ndarray) -> Library:
    """The features at the model's physics rows for parameters theta (the vocabulary's fitted model)."""
    from sim.diagnosis.attitude import world_to_body
    from sim.diagnosis.kernels import smooth_segments

    q = model.vocab.quantities(theta)
    sig = model.sig
    F, tau, T = model.thrusts(q)
    R, vel, _ = model.pose(q.mocap_delay_s)
    vW = vel.copy()
    vW[:, 2] = vW[:, 2] / q.mocap_scale
    vb = world_to_body(R, vW)
    w = model.p_gyro - q.gyro_bias_rad_s
    f, wd = model._rigid_body(q, F, tau, R, vel)
    rows = model.p_rows
    cmd = smooth_segments(sig.pwm, model.k_rot, sig.grid.segments)[rows]
    cmd_rate = smooth_segments(sig.pwm, model.h_rot, sig.grid.segments)[rows]
    step = 1.5 * (np.median(np.diff(model.p_t)) if len(model.p_t) > 1 else sig.dt)
    ang_jerk, jerk, ok1, ok2, model_grid = _model_jerk(model, q, f, step)
    cols, units = {}, {}

    def add(name, x, unit):
        cols[name] = np.nan_to_num(np.asarray(x, float))
        units[name] = unit

    for i, a in enumerate(AXES):
        add(f"rate_{a}", w[:, i], "rad/s")
    for i, a in enumerate(AXES):
        add(f"vel_b{a}", vb[:, i], "m/s")
    n = F.shape[1]
    for k in range(n):
        add(f"thrust_{k + 1}", F[:, k], "N")
    for k in range(n):
        add(f"cmd_{k + 1}", cmd[:, k], model.cfg.vehicle.command_unit)
    for k in range(n):
        add(f"cmd_rate_{k + 1}", cmd_rate[:, k], model.cfg.vehicle.command_unit + "/s")
    add("thrust_total", T, "N")
    for i, a in enumerate(AXES):
        add(f"rate_{a}*thrust_total", w[:, i] * T, "rad/s N")
    for i, a in enumerate(AXES):
        add(f"thrust_total*vel_b{a}", T * vb[:, i], "N m/s")
    add("height", model.height(q), "m")
    add("vbat", model.p_V, "V")
    for i, a in enumerate(AXES):
        add(f"ang_jerk_{a}", ang_jerk[:, i], "rad/s^3")
    for i, a in enumerate(AXES):
        add(f"jerk_b{a}", jerk[:, i], "m/s^3")

    # the nominal model's sensitivity of each physics signal to each rotor's thrust (for the readings' ranges)
    af = model.airframe
    J = q.inertia_kgm2
    sens = {}
    kappa = np.array([np.polyval(af.torque_poly[k][::-1], 1.0) / max(np.polyval(af.thrust_poly[k][::-1], 1.0), 1e-12)
                      for k in range(n)])
    for k in range(n):
        x_k, y_k = af.position_m[k, 0], af.position_m[k, 1]
        sens[("ang_acc_x", f"thrust_{k + 1}")] = y_k / J[0]
        sens[("ang_acc_y", f"thrust_{k + 1}")] = -x_k / J[1]
        sens[("ang_acc_z", f"thrust_{k + 1}")] = -af.spin[k] * kappa[k] / J[2]
        sens[("acc_z", f"thrust_{k + 1}")] = 1.0 / q.mass_kg
    names = list(cols)
    return Library(names, np.column_stack([cols[k] for k in names]), units, ok1 & ok2, sens, model_grid)
