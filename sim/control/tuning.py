"""Gains from a flight: design each loop of the flight software for the vehicle identified from its recordings.

`qball tune` (backend/commands/tune.py) identifies the vehicle with `qball calibrate`
(sim/diagnosis/calibrate.py: rotor thrust gains and lags, inertia, drag, the
motion capture's delay, measured columns only), then designs here, loop by loop,
on the linearized loops of sim/control/stability.py with the flight software
configured on the vehicle *file* (what the station flies with: the LQR is
designed on it, its motor model runs at the file's bandwidth) flying the
*identified* vehicle:

1. attitude (roll, pitch), the inner loop first: one knob, the LQR weight r
   (controller quanser) or a common scale of the inner PID's gains (pid),
   chosen among `inner_r_factors` / `pid_scale_factors` so the loop crosses over
   closest to its target (default: where the current gains cross over on the file,
   i.e. the design's bandwidth restored on the vehicle that flies) with at least
   its phase and gain margins;
2. height and heading: a common scale of the PID's gains, the same way;
3. position (x and y): every combination of the current gains times
   `kp_factors`, `kd_factors`, `ki_factors` is checked on the margins; those that
   pass are flown in the simulator on the identified vehicle (`prediction`: the
   mission, its seed) and the one with the smallest RMS + weight x max cross-track
   error is proposed.

A loop whose flight did not move it enough (`excitation`) is not designed: its
current gains stay and the report says which loop and why.  Everything is
declared in configs/tuning/targets.yaml (TuningTargets).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydantic import Field

from sim.config import CONFIG_DIR, ConfigError, SimConfig, _Strict, apply_overrides, load
from sim.control.gains import GainsConfig
from sim.control import stability as stab
from sim.control.stability import step_figures  # noqa: F401  (the loop tables use it; was defined here)


class LoopTarget(_Strict):
    crossover_rad_s: float | None = Field(None, gt=0, le=1000, description="target gain crossover, rad/s "
                                          "(None: the current gains' on the vehicle file)")
    crossover_tolerance: float = Field(2.0, ge=1.0, le=10.0, description="a candidate crosses over within the "
                                       "target divided or multiplied by this (attitude: the position design picks "
                                       "among them by the predicted flight)")
    phase_margin_min_deg: float = Field(ge=0, le=90, description="at least this phase margin, deg")
    gain_margin_min_db: float = Field(ge=0, le=40, description="at least this gain margin (up and down), dB")


class PositionTarget(_Strict):
    phase_margin_min_deg: float = Field(ge=0, le=90)
    gain_margin_min_db: float = Field(ge=0, le=40)
    kp_factors: list[float] = Field(min_length=1, max_length=12)
    kd_factors: list[float] = Field(min_length=1, max_length=12)
    ki_factors: list[float] = Field(min_length=1, max_length=12)
    max_flights: int = Field(ge=1, le=400, description="candidates flown in the simulator, at most")


class PredictionSettings(_Strict):
    mission: str = "scenario1"
    seed: int = 0
    max_cross_track_weight: float = Field(0.5, ge=0, le=10)
    no_worse_than_current: bool = Field(True, description="propose only candidates whose predicted RMS and max "
                                        "cross-track errors are both at most the current gains' (when one is)")


class ExcitationSettings(_Strict):
    min_position_step_m: float = Field(gt=0)
    min_height_step_m: float = Field(gt=0)
    min_yaw_step_rad: float = Field(gt=0)
    min_yaw_rate_rms_rad_s: float = Field(gt=0)
    min_attitude_rate_rms_rad_s: float = Field(gt=0)


class TuningTargets(_Strict):
    height: LoopTarget
    attitude: LoopTarget
    heading: LoopTarget
    position: PositionTarget
    inner_r_factors: list[float] = Field(min_length=1, max_length=30)
    inner_pid_factors: list[float] = Field(min_length=1, max_length=30)
    scale_range: tuple[float, float] = Field(description="common scale of a height or heading PID's gains searched "
                                             "within (log-spaced, `scale_steps` values)")
    scale_steps: int = Field(ge=2, le=400)
    prediction: PredictionSettings = PredictionSettings()
    excitation: ExcitationSettings


def load_targets(path: str | Path | None = None) -> TuningTargets:
    return load(TuningTargets, path or CONFIG_DIR / "tuning" / "targets.yaml")


GROUPS = ("attitude", "height", "heading", "position")


def group_of(loop_name: str) -> str:
    for key, group in (("height", "height"), ("roll", "attitude"), ("pitch", "attitude"), ("heading", "heading"),
                       ("position", "position"), ("trajectory", "trajectory")):
        if loop_name.startswith(key):
            return group
    return "other"


# ------------------------------------------------------------------ excitation
def _largest_step(rec, col: str) -> float:
    if col not in rec:
        return 0.0
    v = np.asarray(rec[col], float)
    v = v[np.isfinite(v)]
    return float(np.ptp(v)) if v.size else 0.0


def _rate_rms(rec, col: str) -> float:
    if col not in rec:
        return 0.0
    from sim.analysis.step_response import airborne
    v = np.asarray(rec[col], float)[airborne(rec)]
    v = v[np.isfinite(v)]
    return float(np.sqrt(np.mean((v - v.mean()) ** 2))) if v.size else 0.0


def excitation_problems(recs, ex: ExcitationSettings, skipped: dict[str, str] | None = None) -> dict[str, str]:
    """Loop group -> why the flights cannot show its response (absent: enough excitation)."""
    out: dict[str, str] = {}
    step = max((max(_largest_step(r, "cmd_x"), _largest_step(r, "cmd_y")) for r in recs), default=0.0)
    if step < ex.min_position_step_m:
        out["position"] = (f"the position set point never moves by {ex.min_position_step_m:g} m or more "
                           f"(largest {step:.3f} m in x or y): fly a waypoint leg")
    h = max((_largest_step(r, "cmd_z") for r in recs), default=0.0)
    if h < ex.min_height_step_m:
        out["height"] = (f"the height set point never moves by {ex.min_height_step_m:g} m or more "
                         f"(largest {h:.3f} m): fly a take-off or a height step")
    yaw = max((_largest_step(r, "cmd_yaw") for r in recs), default=0.0)
    rz = max((_rate_rms(r, "gyro_z") for r in recs), default=0.0)
    if yaw < ex.min_yaw_step_rad and rz < ex.min_yaw_rate_rms_rad_s:
        out["heading"] = (f"the heading set point never moves by {math.degrees(ex.min_yaw_step_rad):.0f} deg "
                          f"(largest {math.degrees(yaw):.1f} deg) and the yaw rate's RMS in flight is "
                          f"{rz:.3f} rad/s (< {ex.min_yaw_rate_rms_rad_s:g}): fly a heading change")
    rxy = max((min(_rate_rms(r, "gyro_x"), _rate_rms(r, "gyro_y")) for r in recs), default=0.0)
    if rxy < ex.min_attitude_rate_rms_rad_s:
        out["attitude"] = (f"the roll and pitch rates' RMS in flight is {rxy:.3f} rad/s "
                           f"(< {ex.min_attitude_rate_rms_rad_s:g}): the attitude loop was hardly moved")
    skipped = skipped or {}
    for eff, why in skipped.items():
        if eff in ("inertia_error", "motor_lag_mismatch") and "attitude" not in out:
            out["attitude"] = f"calibration could not fit {eff} ({why})"
        if eff == "motor_gain_mismatch" and "height" not in out:
            out["height"] = f"calibration could not fit {eff} ({why})"
    if "attitude" in out and "position" not in out:
        out["position"] = "it rides on the attitude loop, which is not tuned (" + out["attitude"] + ")"
    return out


# ------------------------------------------------------------------ the identified vehicle
def identified_sim(values: dict[str, dict[str, float]], base: SimConfig) -> SimConfig:
    """The simulator config of the vehicle file `base` flying as identified: each fitted effect's patch applied."""
    from sim.config import merge_patch
    from sim.effects import REGISTRY

    patch: dict = {}
    for name, v in values.items():
        patch = merge_patch(patch, REGISTRY[name].to_patch(v, base))
    return apply_overrides(base, patch, "identified vehicle")


def plant_vehicle(sim: SimConfig):
    """The vehicle as it flies in this simulator config (its hidden physics folded into a vehicle file's terms)."""
    from sim.config import VehicleConfig
    from sim.effects.base import Quantities
    from sim.effects import REGISTRY

    q = Quantities.nominal(sim)
    for name, eff in REGISTRY.items():
        entry = getattr(sim.environment, name, None) if eff.config is not None else None
        if entry is not None and entry.enabled:
            eff.apply(eff.from_config(entry, sim), q)
    data = sim.vehicle.model_dump()
    data["mass_kg"] = float(q.mass_kg)
    data["jxx_kgm2"], data["jyy_kgm2"], data["jzz_kgm2"] = (float(x) for x in q.inertia_kgm2)
    gain = np.asarray(q.rotor_gain, float)
    for r, k, w in zip(data["rotors"], gain, np.asarray(q.rotor_bandwidth_rad_s, float)):
        r["thrust_n"] = [c * float(k) for c in r["thrust_n"]]
        r["torque_nm"] = [c * float(k) for c in r["torque_nm"]]
        r["bandwidth_rad_s"] = float(w)
    return VehicleConfig.model_validate(data)


def loop_table(g: GainsConfig, vehicle, plant) -> list[dict]:
    """Per loop: margins and crossover, predicted step (on `plant`, the flight software configured on `vehicle`)."""
    out = []
    for loop in stab.flight_loops(g, vehicle, plant):
        m = stab.margins(loop)
        st = step_figures(loop) or {}
        out.append({"loop": loop.name, "group": group_of(loop.name), **m.to_dict(),
                    **{k: st.get(k) for k in ("rise_s", "overshoot_pct", "settling_s")}})
    return out


# ------------------------------------------------------------------ the design
def _try(g: GainsConfig, patch: dict) -> GainsConfig | None:
    try:
        return apply_overrides(g, patch, "tuned gains")
    except (ConfigError, ValueError):
        return None


def _group_ok(g: GainsConfig, vehicle, plant, group: str, t) -> tuple[bool, list[stab.Margins]]:
    ms = [stab.margins(lp) for lp in stab.flight_loops(g, vehicle, plant) if group_of(lp.name) == group]
    ok = all(m.stable and m.phase_margin_deg >= t.phase_margin_min_deg and m.gain_margin_db >= t.gain_margin_min_db
             for m in ms)
    return ok, ms


def _crossover(ms: list[stab.Margins]) -> float | None:
    ws = [m.crossover_rad_s for m in ms if m.crossover_rad_s]
    return min(ws) if ws else None


def _knob(group: str, g: GainsConfig, f: float) -> dict:
    if group == "attitude":
        if g.controller == "quanser":
            return {"inner_lqr": {"r": g.inner_lqr.r * f}}
        c = g.cascade
        return {"cascade": {"inner_kp": c.inner_kp * f, "inner_ki": c.inner_ki * f, "inner_kd": c.inner_kd * f}}
    if group == "height":
        h = g.height
        return {"height": {k: getattr(h, k) * f for k in ("kp", "ki", "kd", "ki_takeoff", "ki_landing")}}
    if group == "heading":
        return {"heading": {"kp": g.heading.kp * f, "kd": g.heading.kd * f}}
    raise ValueError(group)


@dataclass
class Decision:
    group: str
    tuned: bool
    why: str
    detail: dict = field(default_factory=dict)


def design_scaled(g: GainsConfig, vehicle, plant, group: str, t: LoopTarget, factors, check) -> tuple[GainsConfig, Decision]:
    """One knob of one loop: the factor that crosses over closest to the target with the required margins."""
    ok0, ms_file = _group_ok(g, vehicle, vehicle, group, t)
    target = t.crossover_rad_s or _crossover(ms_file)
    best = None
    for f in factors:
        cand = _try(g, _knob(group, g, f))
        if cand is None or check(cand):
            continue
        ok, ms = _group_ok(cand, vehicle, plant, group, t)
        wc = _crossover(ms)
        if not ok or wc is None or target is None:
            continue
        d = abs(math.log(wc / target))
        if best is None or d < best[0] - 1e-9:
            best = (d, f, cand, wc)
    if best is not None and best[0] > math.log(t.crossover_tolerance):
        best = None
    if best is None:
        return g, Decision(group, False, f"no candidate crosses over within x{t.crossover_tolerance:g} of "
                                         f"{_f(target)} rad/s with {t.phase_margin_min_deg:g} deg and "
                                         f"{t.gain_margin_min_db:g} dB on the identified vehicle: current gains kept")
    _, f, cand, wc = best
    return cand, Decision(group, True, f"crossover {wc:.3g} rad/s (target {target:.3g}) with factor {f:g}",
                          {"factor": f, "crossover_rad_s": wc, "target_rad_s": target})


def _f(v) -> str:
    return "-" if v is None else f"{v:.3g}"


def inner_candidates(g: GainsConfig, vehicle, plant, t: TuningTargets, check) -> tuple[list, float | None]:
    """[(factor, gains, crossover)] of the attitude knob with the attitude targets met on the identified vehicle."""
    at = t.attitude
    _, ms_file = _group_ok(g, vehicle, vehicle, "attitude", at)
    target = at.crossover_rad_s or _crossover(ms_file)
    factors = t.inner_r_factors if g.controller == "quanser" else t.inner_pid_factors
    out = []
    for f in factors:
        cand = _try(g, _knob("attitude", g, f))
        if cand is None or check(cand):
            continue
        ok, ms = _group_ok(cand, vehicle, plant, "attitude", at)
        wc = _crossover(ms)
        if ok and wc and target and abs(math.log(wc / target)) <= math.log(at.crossover_tolerance):
            out.append((f, cand, wc))
    return out, target


def _position_patch(g: GainsConfig, fp: float, fd: float, fi: float) -> dict:
    if g.controller == "quanser":
        p = g.position
        return {"position": {"kp": p.kp * fp, "kd": p.kd * fd, "ki": p.ki * fi}}
    c = g.cascade
    return {"cascade": {"kpos": c.kpos * fp, "kv_p": c.kv_p * fd, "kv_i": c.kv_i * fi}}


def tracking(sim: SimConfig, g: GainsConfig, pred: PredictionSettings) -> dict:
    """RMS and max cross-track error (m) of the prediction's mission flown by these gains on this vehicle."""
    from sim.mission import load_waypoint_mission, resolve_mission_path
    from sim.scenario import fly_mission

    mission = load_waypoint_mission(str(resolve_mission_path(pred.mission)))
    m = fly_mission(mission, sim, g, seed=pred.seed).metrics
    rms, mx = m.get("rms_cross_track_error_m"), m.get("max_cross_track_error_m")
    return {"rms_cross_track_m": rms, "max_cross_track_m": mx,
            "score_m": None if rms is None or mx is None else rms + pred.max_cross_track_weight * mx,
            "all_steps_settled": m.get("all_steps_settled")}


def design_position(g: GainsConfig, vehicle, plant, sim: SimConfig, t: TuningTargets, check,
                    progress=None, inner: list | None = None) -> tuple[GainsConfig, Decision]:
    """The position gains (over each inner-loop candidate of `inner`, [(factor, gains, crossover)]) with the
    margins, flown on the identified vehicle: the best predicted tracking wins."""
    pt = t.position
    passing = []
    for fa, g_in, _ in inner or [(1.0, g, None)]:
        for fp, fd, fi in itertools.product(pt.kp_factors, pt.kd_factors, pt.ki_factors):
            cand = _try(g_in, _position_patch(g_in, fp, fd, fi))
            if cand is None or check(cand):
                continue
            ok, ms = _group_ok(cand, vehicle, plant, "position", pt)
            if ok:
                passing.append((min(m.phase_margin_deg for m in ms), (fp, fd, fi, fa), cand))
    if not passing:
        return g, Decision("position", False, f"no candidate gains give the position loop {pt.phase_margin_min_deg:g} "
                                              f"deg and {pt.gain_margin_min_db:g} dB on the identified vehicle: "
                                              "current gains kept")
    if len(passing) > pt.max_flights:       # evenly over the candidates, in their order (inner, kp, kd, ki)
        passing = [passing[int(i)] for i in np.linspace(0, len(passing) - 1, pt.max_flights)]
    now = tracking(sim, g, t.prediction)
    flown = []
    for i, (pm, fac, cand) in enumerate(passing):
        if progress:
            progress(i / len(passing), f"flying candidate {i + 1} of {len(passing)}")
        tr = tracking(sim, cand, t.prediction)
        if tr["score_m"] is not None:
            flown.append((tr, fac, cand, pm))
    if not flown:
        return g, Decision("position", False, "no candidate flew the prediction's mission to its end")
    note = ""
    if t.prediction.no_worse_than_current and now["score_m"] is not None:
        better = [c for c in flown if c[0]["rms_cross_track_m"] <= now["rms_cross_track_m"]
                  and c[0]["max_cross_track_m"] <= now["max_cross_track_m"]]
        if better:
            flown = better
        else:
            note = "; no candidate with the margins tracks as well as the current gains in both RMS and max"
    tr, fac, cand, pm = min(flown, key=lambda c: c[0]["score_m"])
    return cand, Decision("position", True, f"best of {len(passing)} candidates with the margins "
                                            f"(phase margin {pm:.1f} deg) flown on the identified vehicle; "
                                            f"factors kp {fac[0]:g}, kd {fac[1]:g}, ki {fac[2]:g} (inner knob {fac[3]:g}){note}",
                          {"factors": fac, "flown": len(passing), "tracking": tr})


def changed(old: GainsConfig, new: GainsConfig) -> dict[str, tuple]:
    """Dotted path -> (old, new) of every value that differs."""
    def leaves(d, prefix=""):
        for k, v in d.items():
            if isinstance(v, dict):
                yield from leaves(v, f"{prefix}{k}.")
            else:
                yield f"{prefix}{k}", v
    a, b = dict(leaves(old.model_dump())), dict(leaves(new.model_dump()))
    return {k: (a[k], b[k]) for k in a if a[k] != b[k]}


@dataclass
class TuneResult:
    current: GainsConfig
    proposed: GainsConfig
    decisions: list[Decision]
    not_excited: dict[str, str]
    loops_current: list[dict]
    loops_proposed: list[dict]
    loops_file_proposed: list[dict]
    prediction: dict
    changes: dict[str, tuple]


def tune(current: GainsConfig, base: SimConfig, ident: SimConfig, recs, targets: TuningTargets,
         check=lambda g: [], skipped: dict | None = None, progress=None) -> TuneResult:
    """Design gains for the vehicle of `ident` (the file `base` as identified), loop by loop (see the module).

    check: GainsConfig -> list of errors (the station's interlocks on the vehicle file); a candidate with errors is
    never proposed.
    """
    say = progress or (lambda f, m: None)
    vehicle, plant = base.vehicle, plant_vehicle(ident)
    not_excited = excitation_problems(recs, targets.excitation, skipped)
    g = current
    decisions = []
    lo, hi = targets.scale_range
    scales = np.geomspace(lo, hi, targets.scale_steps)
    for group in ("height", "heading"):
        if group in not_excited:
            decisions.append(Decision(group, False, f"not tuned: {not_excited[group]}"))
            continue
        say(0.05, f"designing the {group} loop")
        g, d = design_scaled(g, vehicle, plant, group, getattr(targets, group), scales, check)
        decisions.append(d)
    say(0.1, "designing the attitude loop")
    inner, target = ([], None) if "attitude" in not_excited else inner_candidates(g, vehicle, plant, targets, check)
    if "attitude" in not_excited:
        decisions.append(Decision("attitude", False, f"not tuned: {not_excited['attitude']}"))
    elif not inner:
        at = targets.attitude
        decisions.append(Decision("attitude", False, f"no candidate crosses over within x{at.crossover_tolerance:g} "
                                                     f"of {_f(target)} rad/s with {at.phase_margin_min_deg:g} deg and "
                                                     f"{at.gain_margin_min_db:g} dB on the identified vehicle: "
                                                     "current gains kept"))
    if "position" in not_excited:
        decisions.append(Decision("position", False, f"not tuned: {not_excited['position']}"))
        if inner:                               # no flight to choose by: the crossover closest to the target
            f, g, wc = min(inner, key=lambda c: abs(math.log(c[2] / target)))
            decisions.append(Decision("attitude", True, f"crossover {wc:.3g} rad/s (target {target:.3g}), knob x{f:g}"))
    else:
        g, d = design_position(g, vehicle, plant, ident, targets, check,
                               progress=lambda f, m: say(0.2 + 0.7 * f, m), inner=inner or None)
        decisions.append(d)
        if inner and not d.tuned:
            decisions.insert(-1, Decision("attitude", False, "kept: it is chosen with the position gains, and no "
                                                             "candidate of those has the position loop's margins"))
        if inner and d.tuned:
            fa = d.detail["factors"][3]
            wc = next(c[2] for c in inner if c[0] == fa)
            decisions.insert(-1, Decision("attitude", True, f"crossover {wc:.3g} rad/s (target {target:.3g}, "
                                                            f"within x{targets.attitude.crossover_tolerance:g}), knob "
                                                            f"x{fa:g}: chosen with the position gains by the "
                                                            "predicted flight"))
    say(0.92, "predicting the current and the proposed gains' flights")
    before = tracking(ident, current, targets.prediction)
    after = tracking(ident, g, targets.prediction) if g is not current else before
    return TuneResult(current, g, decisions, not_excited, loop_table(current, vehicle, plant),
                      loop_table(g, vehicle, plant), loop_table(g, vehicle, vehicle),
                      {"mission": targets.prediction.mission, "seed": targets.prediction.seed,
                       "current": before, "proposed": after}, changed(current, g))
