"""Hover trim: what the rotor commands of steady hover say about the vehicle, against its own good flights.

In steady hover the closed loop holds the moments at zero, so the trajectory
shows nothing of a weak rotor or a shifted centre of gravity; the commands do.
With F_i = c (1 + d_i) P_i(u_i) (P_i the airframe's thrust curve, c the
battery's common factor), the rotors' moments per unit thrust

    m = A (P(u)) / sum P(u),   A rows: y_i, -x_i, -s_i k_i   (roll, pitch, yaw; m)

do not depend on the battery, and in steady hover equal the centre of
gravity's lever (dy, -dx) and zero yaw, up to the unit's own rotor
differences.  The unit's good flights give that baseline m_b and its spread;
a flight's m_f is then explained either by

* a rotor k whose thrust changed by delta_k (centre of gravity and weight as in
  the good flights): the delta that brings m back to m_b, or by
* a moved centre of gravity (a payload): the roll and pitch shift of m, which
  must leave the yaw unchanged.

* a rotor k whose reaction torque per unit thrust changed (a shortened or
  damaged propeller: at the thrust hover asks for, a smaller blade turns
  faster and drags less): only the yaw moment moves; rotors of one spin
  direction give the same signature, so the pair is named, not one rotor, or by
* a payload: heavier, with the centre of gravity moved toward it.

The weight is a fourth channel when the log has the battery voltage: the
thrust the nominal curve reads from the commands, T = sum P(u), follows
T = W (V/V_ref)^-n, and the good flights fit W and n (the battery exponent)
together, so a flight at another voltage is compared at its own voltage.

The hypothesis that fits the channels within the baseline's spread is the
finding; when several do, they are reported as indistinguishable.  No IMU or
attitude is needed: this is the check for logs that have neither (CrazyPAD).
"""
from __future__ import annotations

import numpy as np

from sim.airframe import poly_eval
from sim.recording import Recording

MIN_HEIGHT_M = 0.2        # steady hover: above this height ...
MAX_CLIMB_M_S = 0.05      # ... not climbing or sinking faster than this
MIN_ROWS = 200            # fewer steady rows: no trim
BLOCKS = 4                # within-flight spread from this many blocks of the steady rows
SIGNIFICANT_Z = 3.0
MIN_GOOD_FLIGHTS = 3      # a spread between good flights from fewer is no spread: no finding
MIN_WEIGHT_FLIGHTS = 3    # good flights with a battery voltage needed to fit weight and battery exponent
DELTAS = np.linspace(-0.5, 0.5, 2001)    # rotor thrust or torque changes searched, fraction
CHANNELS = ("roll", "pitch", "yaw", "weight")


def steady_hover(rec: Recording) -> np.ndarray:
    """Rows of steady hover: airborne, level in height (estimator or motion-capture height and climb rate)."""
    z = np.asarray(rec["mocap_z"], float) if "mocap_z" in rec else np.full(len(rec), np.nan)
    if "est_vz" in rec and np.isfinite(rec["est_vz"]).any():
        vz = np.asarray(rec["est_vz"], float)
    else:
        t = np.asarray(rec["t"], float)
        vz = np.gradient(z, t)
    ok = np.isfinite(z) & np.isfinite(vz) & (z > MIN_HEIGHT_M) & (np.abs(vz) < MAX_CLIMB_M_S)
    for i in range(1, 99):
        if f"pwm{i}" not in rec:
            break
        ok &= np.isfinite(rec[f"pwm{i}"])
    return ok


def rotor_thrusts(u: np.ndarray, vehicle) -> np.ndarray:
    """(.., N) thrust of each rotor (N) the nominal curves give for commands u (.., N)."""
    af = vehicle.airframe
    v = np.maximum(np.asarray(u, float) - vehicle.idle_command, 0.0)
    return np.stack([poly_eval(af.thrust_poly[i], v[..., i]) for i in range(af.n)], axis=-1)


def moments_per_thrust(u: np.ndarray, vehicle, gain: np.ndarray | None = None,
                       torque_gain: np.ndarray | None = None) -> np.ndarray:
    """(.., 3) roll, pitch, yaw moments per unit of total thrust (m) of commands u (.., N).

    gain: rotor thrust factors (.., N) (the torque follows the thrust); torque_gain: factors of the
    reaction torque alone.
    """
    af = vehicle.airframe
    F = rotor_thrusts(u, vehicle)
    if gain is not None:
        F = F * gain
    kappa = np.array([af.torque_poly[i][1] / af.thrust_poly[i][1] if af.thrust_poly[i][1] else 0.0
                      for i in range(af.n)])
    x, y = af.position_m[:, 0], af.position_m[:, 1]
    roll, pitch = F @ y, -(F @ x)
    yaw = -((F * kappa * (1.0 if torque_gain is None else torque_gain)) @ af.spin)
    return np.stack([roll, pitch, yaw], axis=-1) / F.sum(axis=-1, keepdims=True)


def hover_trim(rec: Recording, vehicle, name: str = "flight") -> dict:
    """Mean steady-hover commands, their moments per thrust and nominal thrust, with within-flight spreads.

    battery_v is the mean pack voltage over the steady rows (None when the log has none).
    """
    ok = steady_hover(rec)
    if ok.sum() < MIN_ROWS:
        raise ValueError(f"{name}: {int(ok.sum())} rows of steady hover (above {MIN_HEIGHT_M} m, climb under "
                         f"{MAX_CLIMB_M_S} m/s); the trim needs {MIN_ROWS}")
    U = np.column_stack([rec[f"pwm{i}"] for i in range(1, vehicle.n_rotors + 1)])[ok]
    blocks = np.array_split(np.arange(len(U)), BLOCKS)
    mb = np.array([moments_per_thrust(U[b].mean(axis=0), vehicle) for b in blocks])
    thrust = rotor_thrusts(U, vehicle).sum(axis=1)
    lnT_blocks = np.log([thrust[b].mean() for b in blocks])
    V = np.asarray(rec["battery_v"], float)[ok] if "battery_v" in rec else np.full(len(U), np.nan)
    return {"name": name, "rows": int(ok.sum()), "commands": U.mean(axis=0), "m": moments_per_thrust(U.mean(axis=0), vehicle),
            "m_within_std": mb.std(axis=0, ddof=1) / np.sqrt(BLOCKS),
            "thrust_n": float(thrust.mean()), "ln_thrust_within_std": float(lnT_blocks.std(ddof=1) / np.sqrt(BLOCKS)),
            "battery_v": float(V.mean()) if np.isfinite(V).all() else None,
            "command_source": rec.meta.get("pwm_source", "")}


def weight_model(baseline: list[dict]) -> dict | None:
    """ln T = a - n ln V fitted on the good flights (T nominal thrust, V battery): None without voltages.

    Returns a, n (the battery exponent), the residual std s and (A^T A)^-1 for prediction intervals.
    """
    pts = [(b["thrust_n"], b["battery_v"]) for b in baseline if b.get("battery_v")]
    if len(pts) < MIN_WEIGHT_FLIGHTS or len(pts) < len(baseline):
        return None
    T, V = np.array(pts).T
    A = np.column_stack([np.ones(len(T)), -np.log(V)])
    c, *_ = np.linalg.lstsq(A, np.log(T), rcond=None)
    r = np.log(T) - A @ c
    dof = max(len(T) - 2, 1)
    return {"a": float(c[0]), "n": float(c[1]), "s": float(np.sqrt(r @ r / dof)), "cov": np.linalg.inv(A.T @ A)}


def _weight_change(flight: dict, wm: dict | None):
    """(ln of the flight's thrust over the good flights' at its voltage, its std); None when not testable."""
    if wm is None or flight.get("battery_v") is None:
        return None
    x = np.array([1.0, -np.log(flight["battery_v"])])
    pred = wm["a"] + wm["n"] * x[1]
    sd = np.sqrt(wm["s"] ** 2 * (1.0 + x @ wm["cov"] @ x) + flight["ln_thrust_within_std"] ** 2)
    return float(np.log(flight["thrust_n"]) - pred), float(sd)


def compare(flight: dict, baseline: list[dict], vehicle) -> dict:
    """The flight's trim against its good flights: which hypothesis explains the change, with sizes and z.

    z has one entry per channel of CHANNELS (weight None when the logs carry no battery voltage).
    Raises ValueError when the flights' commands are not the same quantity (a duty after battery
    compensation against a mixer request).
    """
    other = [b["name"] for b in baseline if b.get("command_source", "") != flight.get("command_source", "")]
    if other:
        b = next(b for b in baseline if b["name"] == other[0])
        raise ValueError(f"{flight['name']}: its motor commands are the {flight.get('command_source') or 'pwm columns'}, "
                         f"those of good flight {other[0]} the {b.get('command_source') or 'pwm columns'}: "
                         f"a trim compares like with like (use good flights logged the same way)")
    mb = np.array([b["m"] for b in baseline])
    m0 = mb.mean(axis=0)
    # spread: between good flights (what a new good flight can do) and within this flight
    between = mb.std(axis=0, ddof=1) if len(mb) > 1 else np.zeros(3)
    sd = np.sqrt(between ** 2 + flight["m_within_std"] ** 2 + 1e-12)
    dm = flight["m"] - m0
    z = dm / sd
    wm = weight_model(baseline)
    wc = _weight_change(flight, wm)
    z_all = list(z) + [None if wc is None else wc[0] / wc[1]]
    tested = [abs(v) for v in z_all if v is not None]
    out = {"flight": flight["name"], "baseline": [b["name"] for b in baseline], "moment_change_m": dm.tolist(),
           "channels": list(CHANNELS), "z": z_all, "hypotheses": [],
           "changed": bool(max(tested) > SIGNIFICANT_Z and len(baseline) >= MIN_GOOD_FLIGHTS)}
    if wm is not None:
        out["battery_exponent"] = wm["n"]
        if wc is not None:
            out["weight_change"] = float(np.expm1(wc[0]))
            out["weight_change_std"] = float(wc[1])
    else:
        out["weight_untestable"] = ("the logs carry no battery voltage" if flight.get("battery_v") is None
                                    or any(b.get("battery_v") is None for b in baseline)
                                    else f"fewer than {MIN_WEIGHT_FLIGHTS} good flights")

    def misfit(moments: np.ndarray, ln_weight: float | None = None) -> np.ndarray:
        """z of what a hypothesis leaves unexplained, per channel tested (moments (.., 3))."""
        r = (moments - m0) / sd
        if wc is None:
            return np.sqrt((r ** 2).sum(axis=-1))
        w = ((wc[0] if ln_weight is None else ln_weight) / wc[1]) ** 2
        return np.sqrt((r ** 2).sum(axis=-1) + w)

    u = flight["commands"]
    F = rotor_thrusts(u, vehicle)
    # a payload or a moved battery: roll and pitch follow the centre of gravity, yaw must not change
    cg = {"kind": "cg_offset", "dy_m": float(dm[0]), "dx_m": float(-dm[1]),
          "misfit_z": float(misfit(np.array([m0[0], m0[1], flight["m"][2]])))}
    out["hypotheses"].append(cg)
    if wc is not None:
        frac = float(np.expm1(wc[0]))
        payload = {"kind": "payload", "mass_kg": frac * vehicle.mass_kg, "mass_std_kg": wc[1] * vehicle.mass_kg,
                   "dy_m": float(dm[0]), "dx_m": float(-dm[1]),
                   "misfit_z": float(misfit(np.array([m0[0], m0[1], flight["m"][2]]), 0.0))}
        if frac > 0:   # where the payload sits: the centre of gravity moves by w / (M + w) of its position
            payload["at_m"] = [payload["dx_m"] * (1 + frac) / frac, payload["dy_m"] * (1 + frac) / frac]
        out["hypotheses"].append(payload)
    # rotor k's thrust changed (its torque with it), or its reaction torque alone
    for k in range(vehicle.n_rotors):
        g = np.ones((len(DELTAS), vehicle.n_rotors))
        g[:, k] += DELTAS
        ub = np.broadcast_to(u, g.shape)
        # the weight is the same: the nominal thrust reading is off by the rotor's change
        lnw = None if wc is None else wc[0] + np.log1p(DELTAS * F[k] / F.sum())
        for kind, r in (("motor_gain", misfit(moments_per_thrust(ub, vehicle, gain=g), lnw)),
                        ("rotor_torque", misfit(moments_per_thrust(ub, vehicle, torque_gain=g)))):
            j = int(np.argmin(r))
            # uncertainty of delta: where the misfit^2 rises by one (one std of the channels)
            within = DELTAS[r ** 2 <= r[j] ** 2 + 1.0]
            out["hypotheses"].append({"kind": kind, "rotor": k + 1, "delta": float(DELTAS[j]),
                                      "delta_std": float(0.5 * (within.max() - within.min())),
                                      "misfit_z": float(r[j])})
    fits = sorted(out["hypotheses"], key=lambda h: h["misfit_z"])
    best = fits[0]
    out["best"] = best
    out["indistinguishable"] = [h for h in fits[1:] if h["misfit_z"] < max(SIGNIFICANT_Z, 2 * best["misfit_z"])]
    out["summary"] = _sentence(out, vehicle)
    return out


def _describe(h: dict, vehicle) -> str:
    names = [r.name for r in vehicle.rotors]
    if h["kind"] == "motor_gain":
        return (f"rotor {h['rotor']} ({names[h['rotor'] - 1]}) gives {abs(100 * h['delta']):.0f} ± "
                f"{100 * h['delta_std']:.0f} % {'less' if h['delta'] < 0 else 'more'} thrust than in the good flights")
    if h["kind"] == "rotor_torque":
        return (f"rotor {h['rotor']} ({names[h['rotor'] - 1]}) drags {abs(100 * h['delta']):.0f} ± "
                f"{100 * h['delta_std']:.0f} % {'less' if h['delta'] < 0 else 'more'} reaction torque per unit thrust "
                f"(a shortened or damaged propeller?)")
    side = f"{1000 * abs(h['dy_m']):.1f} mm {'left' if h['dy_m'] > 0 else 'right'}"
    fwd = f"{1000 * abs(h['dx_m']):.1f} mm {'forward' if h['dx_m'] > 0 else 'back'}"
    if h["kind"] == "payload":
        text = (f"{1000 * h['mass_kg']:.1f} ± {1000 * h['mass_std_kg']:.1f} g heavier, the centre of gravity "
                f"{side} and {fwd}")
        if "at_m" in h:
            text += f": a payload at about x {1000 * h['at_m'][0]:+.0f} mm, y {1000 * h['at_m'][1]:+.0f} mm"
        return text
    return f"the centre of gravity moved {side} and {fwd} (a moved battery or payload?)"


def _short(h: dict) -> str:
    if h["kind"] == "motor_gain":
        return f"rotor {h['rotor']} thrust {100 * h['delta']:+.0f} %"
    if h["kind"] == "rotor_torque":
        return f"rotor {h['rotor']} torque {100 * h['delta']:+.0f} %"
    return "a payload" if h["kind"] == "payload" else "a moved centre of gravity"


def _sentence(out: dict, vehicle) -> str:
    shifts = [abs(z) for z in out["z"] if z is not None]
    if len(out["baseline"]) < MIN_GOOD_FLIGHTS:
        return (f"{len(out['baseline'])} good flight(s) give no spread to compare with (largest shift "
                f"{max(shifts):.1f} std against them): a finding needs {MIN_GOOD_FLIGHTS} good flights")
    if not out["changed"]:
        return (f"the hover trim is within the spread of the good flights (largest shift "
                f"{max(shifts):.1f} std; a finding needs {SIGNIFICANT_Z:g}): no change the trim can show")
    best, alt = out["best"], out["indistinguishable"]
    what = _describe(best, vehicle)
    if best["kind"] == "rotor_torque":
        # only the yaw moves: every rotor's torque explains it, those of one spin direction equally
        spin = vehicle.airframe.spin
        same = [h["rotor"] for h in alt if h["kind"] == "rotor_torque" and spin[h["rotor"] - 1] == spin[best["rotor"] - 1]]
        if same:
            what += f"; rotor {', '.join(map(str, same))} of the same spin gives the same yaw: the trim cannot say which"
        alt = [h for h in alt if not (h["kind"] == "rotor_torque" and h["rotor"] in same)]
    if alt:
        what += "; nor tell it apart from " + ", ".join(_short(h) for h in alt)
    return what
