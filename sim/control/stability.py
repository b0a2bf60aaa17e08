"""Linearized closed loops of the flight software, their stability and margins, from the vehicle file and the gains.

Every loop is reduced to one single-input loop L(s) = N(s) / D(s), broken at the
controller output, about hover (small angles, thrust slope at hover):

- height: z'' = b_z a(s) u, b_z = channel_gain[0, 0] / m (m/s^2 per command unit),
  a(s) = w / (s + w) the motor lag (the airframe's mean bandwidth w, rad/s);
  u = kp e + ki int e - kd zdot_f with the climb rate through the estimator's
  sonar filter ws / (s + ws) (sim/control/altitude.py; in flight, take-off and
  landing integrator gains each).
- attitude (roll, pitch): theta'' = b a(s) u, b = channel_gain[ch, ch] / J.  The
  LQR (controller quanser) feeds back [e, rate, actuator model, int e], the loop
  is K (sI - A)^-1 B on the model of sim/control/lqr.py; the PID (controller pid)
  is kp e + ki int e - kd rate (sim/control/attitude.py).
- heading: psi'' = b_yaw a(s) u, u = kp e - kd rate.
- position (x on pitch; y on roll is the same with the roll loop): x'' = g theta,
  theta = T(s) theta_cmd the closed inner loop above; the Quanser PID (kp e + ki
  int e - kd v_f), the proposed cascade ((kv_p + kv_i / s)(kpos e - v_f)) or the
  trajectory follower (kp e + kd edot + ki int e) / g, with the velocity through
  the estimator's filter wv / (s + wv).

Not modelled: the 200 Hz sampling and the motion-capture delay (a few degrees of
phase at these crossovers), saturations (tlimit, climit: a stable linear loop is
what is asked of a gain change), and the SO(3) follower (nonlinear by design).

With `plant` (a second vehicle: the one that flies, e.g. identified from a flight by `qball tune`) the
loops are those of the flight software designed and configured on `vehicle` (its file: the LQR gain,
the actuator model the LQR feeds back, the hover point) flying `plant`: the attitude LQR then reads
u = -(k_e + k_i / s) e - k_r rate - k_v v_hat with v_hat = w_n / (s + w_n) u the flight software's
motor model at the file's bandwidth w_n, while the plant's motors lag at their own bandwidth.

A loop passes when its closed-loop characteristic polynomial D + N has every root
in the open left half plane, its phase margin (at every gain crossover) is at
least `phase_margin_deg` and its gain margin (every phase crossover, above and
below: these loops with integrators are conditionally stable, so lowering a
gain can destabilise them too) at least `gain_margin_db`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.polynomial import polynomial as P

from sim.config import VehicleConfig
from sim.control.gains import GainsConfig
from sim.control.lqr import attitude_lqr_gain, attitude_model

GRAVITY_M_S2 = 9.81
FREQ_GRID_RAD_S = np.logspace(-4, 4, 20000)      # the margins are read off this grid


# polynomials in s, coefficients in ascending powers (numpy.polynomial convention)
def _mul(*ps) -> np.ndarray:
    out = np.array([1.0])
    for p in ps:
        out = P.polymul(out, np.atleast_1d(np.asarray(p, float)))
    return out


def _add(a, b) -> np.ndarray:
    return P.polyadd(np.atleast_1d(np.asarray(a, float)), np.atleast_1d(np.asarray(b, float)))


S = np.array([0.0, 1.0])          # s


def _lag(w: float) -> tuple[np.ndarray, np.ndarray]:
    """w / (s + w) as (num, den)."""
    return np.array([w]), np.array([w, 1.0])


@dataclass
class Loop:
    """L(s) = num / den (ascending coefficients), broken at the controller output.

    fields: the gains (dotted paths of GainsConfig) the loop is made of, to name in a refusal."""

    name: str
    num: np.ndarray
    den: np.ndarray
    fields: tuple[str, ...] = ()
    ref_num: np.ndarray | None = None    # set point -> output: ref_num / characteristic (None: not a tracking loop)

    def characteristic(self) -> np.ndarray:
        """The closed loop's characteristic polynomial den + num (ascending coefficients)."""
        return _add(self.den, self.num)

    def poles(self) -> np.ndarray:
        c = np.trim_zeros(self.characteristic(), "b")
        return P.polyroots(c) if len(c) > 1 else np.zeros(0)

    def closed_loop(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(num, den) of the set point -> output transfer (ascending coefficients), or None."""
        return None if self.ref_num is None else (np.asarray(self.ref_num, float), self.characteristic())

    def response(self, w: np.ndarray = FREQ_GRID_RAD_S) -> np.ndarray:
        s = 1j * w
        return P.polyval(s, self.num) / P.polyval(s, self.den)


@dataclass
class Margins:
    name: str
    stable: bool
    max_real_pole: float             # 1/s; < 0 stable
    phase_margin_deg: float          # smallest over the gain crossovers (inf: none)
    gain_margin_db: float            # smallest |20 log10 |L|| over the phase crossovers (inf: none)
    crossover_rad_s: float | None

    def to_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in self.__dict__.items()}


def margins(loop: Loop) -> Margins:
    poles = loop.poles()
    max_re = float(np.max(poles.real)) if len(poles) else -np.inf
    w = FREQ_GRID_RAD_S
    L = loop.response(w)
    mag_db = 20 * np.log10(np.abs(L))
    phase = np.degrees(np.unwrap(np.angle(L)))
    pm, wc = np.inf, None
    for i in np.nonzero(np.diff(np.sign(mag_db)) != 0)[0]:
        f = mag_db[i] / (mag_db[i] - mag_db[i + 1])
        ph = phase[i] + f * (phase[i + 1] - phase[i])
        m = (ph + 180.0) % 360.0          # distance above -180 deg (mod a turn)
        m = min(m, 360.0 - m)
        if m < pm:
            pm, wc = m, float(w[i] * (w[i + 1] / w[i]) ** f)
    gm = np.inf
    rel = (phase + 180.0) / 360.0          # crosses an integer where the phase is -180 deg (mod 360)
    for i in np.nonzero(np.floor(rel[:-1]) != np.floor(rel[1:]))[0]:
        f = (np.ceil(min(rel[i], rel[i + 1])) - rel[i]) / (rel[i + 1] - rel[i])
        gm = min(gm, abs(mag_db[i] + f * (mag_db[i + 1] - mag_db[i])))
    return Margins(loop.name, bool(max_re < 0), max_re, float(pm), float(gm), wc)


# ------------------------------------------------------------------ the loops of the flight software
def _pid_num(kp: float, ki: float, kd: float) -> np.ndarray:
    """(kd s^2 + kp s + ki): the PID times s."""
    return np.array([ki, kp, kd])


def _rigid(b: float, w: float) -> tuple[np.ndarray, np.ndarray]:
    """b w / (s^2 (s + w)): a double integrator behind the motor lag."""
    return np.array([b * w]), _mul([0, 0, 1.0], [w, 1.0])


def pid_filtered_loop(name: str, kp: float, ki: float, kd: float, wf: float | None,
                      plant: tuple[np.ndarray, np.ndarray], fields: tuple[str, ...] = ()) -> Loop:
    """kp + ki / s + kd s F(s) (F = wf / (s + wf), or 1 when wf is None) in series with the plant (num, den).

    The derivative acts on the measured rate, not the error: the set point enters through (kp s + ki) / s.
    """
    pn, pd = plant
    if wf is None:
        cn, cd = _pid_num(kp, ki, kd), S
        rn = _mul([ki, kp], pn)
    else:
        # ((kp s + ki)(s + wf) + kd wf s^2) / (s (s + wf))
        cn = _add(_mul([ki, kp], [wf, 1.0]), [0, 0, kd * wf])
        cd = _mul(S, [wf, 1.0])
        rn = _mul([ki, kp], [wf, 1.0], pn)
    return Loop(name, _mul(cn, pn), _mul(cd, pd), fields, rn)


def height_loops(g: GainsConfig, vehicle: VehicleConfig, plant: VehicleConfig | None = None) -> list[Loop]:
    vehicle = plant or vehicle
    af = vehicle.airframe
    plant = _rigid(float(af.channel_gain[0, 0]) / vehicle.mass_kg, af.mean_bandwidth_rad_s)
    h, ws = g.height, g.estimator.sonar_filter_rad_s
    return [pid_filtered_loop(f"height loop ({phase})", h.kp, ki, h.kd, ws, plant,
                              ("height.kp", f"height.{kname}", "height.kd", "estimator.sonar_filter_rad_s"))
            for phase, ki, kname in (("in flight", h.ki, "ki"), ("take-off", h.ki_takeoff, "ki_takeoff"),
                                     ("landing", h.ki_landing, "ki_landing"))]


def _axis(axis: str) -> tuple[int, str]:
    return {"roll": (1, "jxx_kgm2"), "pitch": (2, "jyy_kgm2")}[axis]


def attitude_loop(g: GainsConfig, vehicle: VehicleConfig, axis: str,
                  plant: VehicleConfig | None = None) -> tuple[Loop, tuple[np.ndarray, np.ndarray]]:
    """(the inner loop, its closed-loop transfer angle / angle command as (num, den))."""
    from scipy.signal import ss2tf

    ch, jname = _axis(axis)
    if plant is not None and g.controller == "quanser":
        return _lqr_on_plant(g, vehicle, plant, axis)
    vehicle = plant or vehicle
    af = vehicle.airframe
    w = af.mean_bandwidth_rad_s
    if g.controller == "quanser":
        A, B = attitude_model(vehicle, axis)
        K = attitude_lqr_gain(vehicle, axis, g.inner_lqr.q, g.inner_lqr.r)[None, :]
        n, d = ss2tf(A, B, K, np.zeros((1, 1)))
        loop = Loop(f"{axis} loop (LQR)", np.asarray(n[0], float)[::-1], np.asarray(d, float)[::-1],
                    ("inner_lqr.q", "inner_lqr.r"))
        # e = angle - command: the command enters through k_angle (u) and the integral state (s' = -command)
        Bc = B * K[0, 0] + np.array([[0.0], [0.0], [0.0], [-1.0]])
        tn, td = ss2tf(A - B @ K, Bc, np.array([[1.0, 0.0, 0.0, 0.0]]), np.zeros((1, 1)))
        loop.ref_num = np.asarray(tn[0], float)[::-1]
        return loop, (loop.ref_num, np.asarray(td, float)[::-1])
    c = g.cascade
    pn, pd = _rigid(float(af.channel_gain[ch, ch]) / getattr(vehicle, jname), w)
    loop = pid_filtered_loop(f"{axis} loop (PID)", c.inner_kp, c.inner_ki, c.inner_kd, None, (pn, pd),
                             ("cascade.inner_kp", "cascade.inner_ki", "cascade.inner_kd"))
    # the derivative acts on the gyro rate, not the error: T = P (kp s + ki) / (s D_P + P_n (kd s^2 + kp s + ki))
    return loop, (_mul(pn, [c.inner_ki, c.inner_kp]), loop.characteristic())


def _lqr_on_plant(g: GainsConfig, vehicle: VehicleConfig, plant: VehicleConfig,
                  axis: str) -> tuple[Loop, tuple[np.ndarray, np.ndarray]]:
    """The LQR designed on `vehicle` (its gain and actuator model) flying `plant`, as transfer functions.

    u = -F(s) [(k_e + k_i / s)(theta - cmd) + k_r s theta], F = (s + w_n) / (s + w_n (1 + k_v)) the
    actuator-model feedback closed; theta = P(s) u with P the plant's b_p w_p / (s^2 (s + w_p)).
    On plant == vehicle this is the state-space loop above (the tests check it).
    """
    ch, jname = _axis(axis)
    k_e, k_r, k_v, k_i = attitude_lqr_gain(vehicle, axis, g.inner_lqr.q, g.inner_lqr.r)
    w_n = vehicle.airframe.mean_bandwidth_rad_s
    pn, pd = _rigid(float(plant.airframe.channel_gain[ch, ch]) / getattr(plant, jname),
                    plant.airframe.mean_bandwidth_rad_s)
    fn, fd = np.array([w_n, 1.0]), np.array([w_n * (1.0 + k_v), 1.0])
    num = _mul(fn, [k_i, k_e, k_r], pn)
    den = _mul(fd, S, pd)
    loop = Loop(f"{axis} loop (LQR)", num, den, ("inner_lqr.q", "inner_lqr.r"), _mul(fn, [k_i, k_e], pn))
    return loop, (loop.ref_num, loop.characteristic())


def heading_loop(g: GainsConfig, vehicle: VehicleConfig, plant: VehicleConfig | None = None) -> Loop:
    vehicle = plant or vehicle
    af = vehicle.airframe
    pn, pd = _rigid(float(af.channel_gain[3, 3]) / vehicle.jzz_kgm2, af.mean_bandwidth_rad_s)
    return Loop("heading loop", _mul([g.heading.kp, g.heading.kd], pn), pd, ("heading.kp", "heading.kd"),
                _mul([g.heading.kp], pn))


def position_loops(g: GainsConfig, vehicle: VehicleConfig, axis: str, plant: VehicleConfig | None = None) -> list[Loop]:
    """The waypoint position loop and the trajectory follower (pid) over this inner axis."""
    _, (tn, td) = attitude_loop(g, vehicle, axis, plant)
    wv = g.estimator.velocity_filter_rad_s
    # x'' = g theta: plant = g T(s) / s^2
    plant = (_mul([GRAVITY_M_S2], tn), _mul([0, 0, 1.0], td))
    which = "x" if axis == "pitch" else "y"
    inner = attitude_loop(g, vehicle, axis)[0].fields
    wv_field = ("estimator.velocity_filter_rad_s",)
    loops = []
    if g.controller == "quanser":
        p = g.position
        loops.append(pid_filtered_loop(f"position loop {which} (Quanser PID)", p.kp, p.ki, p.kd, wv, plant,
                                       ("position.kp", "position.ki", "position.kd", *wv_field, *inner)))
    else:
        c = g.cascade
        # tilt = (kv_p + kv_i / s)(kpos e - s F x): ((kv_p s + kv_i)(kpos (s + wv) + wv s)) / (s (s + wv))
        cn = _mul([c.kv_i, c.kv_p], _add([c.kpos * wv, c.kpos], [0, wv]))
        cd = _mul(S, [wv, 1.0])
        loops.append(Loop(f"position loop {which} (cascade)", _mul(cn, plant[0]), _mul(cd, plant[1]),
                          ("cascade.kpos", "cascade.kv_p", "cascade.kv_i", *wv_field, *inner),
                          _mul([c.kv_i, c.kv_p], [c.kpos * wv, c.kpos], plant[0])))
    if g.trajectory.follower == "pid":
        f = g.trajectory.pid
        loops.append(pid_filtered_loop(f"trajectory follower {which} (PID)", f.kp / GRAVITY_M_S2,
                                       f.ki / GRAVITY_M_S2, f.kd / GRAVITY_M_S2, wv, plant,
                                       ("trajectory.pid.kp", "trajectory.pid.kd", "trajectory.pid.ki", *wv_field, *inner)))
    return loops


def flight_loops(g: GainsConfig, vehicle: VehicleConfig, plant: VehicleConfig | None = None) -> list[Loop]:
    """Every loop of the flight software these gains fly with on this vehicle (flying `plant`, if given)."""
    loops = height_loops(g, vehicle, plant)
    for axis in ("roll", "pitch"):
        loops.append(attitude_loop(g, vehicle, axis, plant)[0])
    loops.append(heading_loop(g, vehicle, plant))
    for axis in ("pitch", "roll"):
        loops += position_loops(g, vehicle, axis, plant)
    return loops


def loop_margins(g: GainsConfig, vehicle: VehicleConfig, plant: VehicleConfig | None = None) -> list[Margins]:
    return [margins(loop) for loop in flight_loops(g, vehicle, plant)]


# ------------------------------------------------------------------ predicted step response
def step_figures(loop: Loop, band: float = 0.05) -> dict | None:
    """Rise (10-90 %), overshoot and settling (within `band` of the final value) of the loop's set-point step."""
    from scipy.signal import step

    cl = loop.closed_loop()
    if cl is None:
        return None
    num, den = cl
    poles = loop.poles()
    if not len(poles) or np.max(poles.real) >= 0:
        return {"rise_s": None, "overshoot_pct": None, "settling_s": None, "stable": False}
    slow = float(np.min(np.abs(poles.real[poles.real < 0])))
    t = np.linspace(0.0, min(12.0 / slow, 120.0), 6000)
    _, y = step((np.trim_zeros(num[::-1], "f"), np.trim_zeros(den[::-1], "f")), T=t)
    final = float(y[-1])
    if not abs(final) > 1e-9:
        return {"rise_s": None, "overshoot_pct": None, "settling_s": None, "stable": True}
    yn = y / final
    i10, i90 = np.argmax(yn >= 0.1), np.argmax(yn >= 0.9)
    out_of_band = np.flatnonzero(np.abs(yn - 1.0) > band)
    settle = float(t[out_of_band[-1] + 1]) if out_of_band.size and out_of_band[-1] + 1 < len(t) else 0.0
    return {"rise_s": float(t[i90] - t[i10]), "overshoot_pct": float(max(0.0, 100 * (yn.max() - 1.0))),
            "settling_s": settle, "stable": True, "t": t, "y": y}
