"""Calibration: a vehicle's own parameters from its known-good flights, validated across flights.

A vehicle file gives published or nominal values; a real vehicle differs by
a few per cent (its mass with markers and battery, each rotor's thrust, its
motors' lag, its sensors' offsets and delay).  `calibrate` fits those with the
diagnosis' own model (sim/diagnosis/model.py, the registry's effects) jointly
over several flights: one parameter vector, every flight's residuals.  Then it
checks the fit is the vehicle's and not one flight's: leave one flight out, fit
the others, and compare the held-out flight's residual with the nominal
vehicle's and with the calibrated one's.

The result is a vehicle file (and, when sensor offsets or the delay were
fitted, a sensors file beside it) that `--vehicle` takes: `qball diagnose
FLIGHT --vehicle CALIBRATED.yaml` then reports what changed since the good
flights.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from sim.config import CONFIG_DIR, SimConfig, apply_overrides, read_vehicle_yaml
from sim.diagnosis.fitting import levenberg_marquardt
from sim.diagnosis.discovery import DRAG_FAMILIES, calibration_discovery, merge_discoveries, with_terms
from sim.diagnosis.effects import Vocabulary
from sim.diagnosis.parallel import IN_PROCESS, FitPool, with_one_blas_thread
from sim.diagnosis.pipeline import GROUPS, Context, load_vehicle_config
from sim.diagnosis.settings import DiagnosisSettings, load_settings
from sim.diagnosis.signals import DiagnosisError
from sim.effects.base import ROT, per_rotor
from sim.recording import Recording

# what a vehicle's own calibration fits: its body and actuators, and constant sensor properties; not the
# flight's circumstances (wind, battery state, ground effect near the floor).  Not the mass: flights measure
# thrust / mass and moment / inertia, so a common thrust scale and the mass are one parameter (the gauge).
# The mass is held (the file's, or a weighed one) and the rotors' thrust gains and the inertia carry the rest.
# Nor the thrust onset (idle_offset): over the narrow band of commands a flight uses, onset and thrust scale
# are one parameter too.
CALIBRATED = ("motor_gain_mismatch", "inertia_error", "motor_lag_mismatch", "body_drag",
              "mocap_latency", "gyro_bias", "accel_bias")
GAUGE = ("flights measure thrust / mass and moment / inertia, not each alone: the mass is held and the thrust "
         "gains scale with it (weigh the vehicle and pass its mass)")


@dataclass
class Calibration:
    effects: list[str]                       # fitted
    skipped: dict[str, str]                  # not fitted, and why
    values: dict[str, dict[str, float]]      # fitted values per effect (the real vehicle's)
    flights: list[str]
    validation: list[dict] = field(default_factory=list)   # leave-one-flight-out, per flight
    cost: float = 0.0
    held: dict = field(default_factory=dict)                 # held, not fitted: {"mass_kg": .., "why": ..}
    at_bound: list[str] = field(default_factory=list)        # "effect.param" the fit left on a search bound
    vehicle: dict[str, float] = field(default_factory=dict)  # fitted vehicle-file values outside the vocabulary

    discovered: dict = field(default_factory=dict)           # discovery.calibration_discovery: terms, low-pass
    yaw: dict = field(default_factory=dict)                  # yaw_gauge: the torque scale taken for the yaw inertia


def _contexts(recs: list[Recording], names: list[str], cfg: SimConfig, st: DiagnosisSettings, say) -> list[Context]:
    out, vocab = [], Vocabulary(cfg)
    for i, (rec, name) in enumerate(zip(recs, names)):
        say(0.3 * i / len(recs), f"preparing {name}")
        try:
            out.append(Context(rec.without_truth(), cfg, st, vocab))
        except DiagnosisError as e:
            raise DiagnosisError(f"{name}: {e}") from None
    return out


def thrust_scale_start(recs: list[Recording], vehicle) -> float | None:
    """Common rotor thrust factor (1 + d) that makes the nominal curves carry the measured specific force.

    Over airborne rows, m * mean(acc_z) / mean(sum F_i(u_i)) (acc_z the body-z specific force, m/s^2).
    A start for the fit: from the file's curves a thrust off by a factor two makes the moments twice too
    large, and the fit would otherwise take the inertia to its bound before it corrects the thrust.
    """
    from sim.diagnosis.trim import rotor_thrusts
    num = den = 0.0
    for rec in recs:
        if "acc_z" not in rec:
            continue
        U = np.column_stack([rec[f"pwm{i}"] for i in range(1, vehicle.n_rotors + 1)])
        acc = np.asarray(rec["acc_z"], float)
        ok = np.isfinite(U).all(axis=1) & np.isfinite(acc) & (U.min(axis=1) > vehicle.idle_command)
        if "mocap_z" in rec:
            ok &= np.asarray(rec["mocap_z"], float) > vehicle.rotor_plane_height_m + vehicle.radius_m
        if ok.sum() < 100:
            continue
        num += vehicle.mass_kg * acc[ok].sum()
        den += rotor_thrusts(U[ok], vehicle).sum()
    return num / den if den > 0 else None


# what the rotation's dynamics fix (the inertia, the motors' lag, the drag and its moment), as against the static
# moment balance (the rotors' relative gains hold the vehicle's trim)
DYNAMICS = ("inertia_error", "motor_lag_mismatch", "body_drag")
DRAG_HEIGHT_MAX_M = 0.1      # the drag's height above the CG is searched in [0, 0.1] m (a rotor plane above the CG)
DRAG_HEIGHT_STEP_M = 1e-3    # its residuals are linear in it: the change per metre from a 1 mm step
DRAG_HEIGHT_ROUNDS = 3       # dynamics fit and height step, alternated


def _blocks(t: np.ndarray, block_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Each time's block of block_s seconds from t[0], and the blocks' sizes (at least 1), for `_block_demeaned`."""
    b = np.floor((t - t[0]) / block_s).astype(int)
    return b, np.maximum(np.bincount(b), 1)


def _block_demeaned(x: np.ndarray, blocks: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """x minus its mean over each block (`_blocks`: blind to a constant per block)."""
    b, size = blocks
    return x - (np.bincount(b, x) / size)[b]


def _fit_stage(ctxs: list[Context], effects: list[str], theta0: np.ndarray,
               trim_block_s: float = 0.0) -> tuple[np.ndarray, float]:
    """One joint Levenberg-Marquardt fit of `effects` over every flight's residuals; with trim_block_s > 0 the
    angular-acceleration residuals have their mean over each block of that length removed."""
    vb = ctxs[0].vocab
    free = vb.indices(effects)
    scale = vb.scale[free]
    lo, hi = vb.lo[free], vb.hi[free]
    per = []
    for c in ctxs:
        chans = [ch for ch in vb.channels(effects) if ch in c.sigma]
        masks = {ch: c.model.valid[ch] for ch in chans}
        plan = c.fitter.plan(chans, masks)
        spans, start = [], 0          # where each angular-acceleration channel's rows sit in the vector, its blocks
        for ch in plan[0]:
            n = int(masks[ch].sum())
            if trim_block_s > 0.0 and ch in ROT and n:
                spans.append((start, start + n, _blocks(c.model.times[ch][masks[ch]], trim_block_s)))
            start += n
        per.append((c, chans, masks, plan, spans))

    def theta_of(z):
        th = theta0.copy()
        th[free] = theta0[free] + z * scale
        return th

    def vector(c, th, chans, masks, plan, spans):
        v = c.fitter.vector(th, chans, masks, plan)
        for a, b, blocks in spans:
            v[a:b] = _block_demeaned(v[a:b], blocks)
        return v

    def fun(z):
        th = theta_of(z)
        return np.concatenate([vector(c, th, *rest) for c, *rest in per])

    x0 = np.clip(theta0[free], lo, hi)
    z0 = (x0 - theta0[free]) / scale
    z, r, _, _, _ = levenberg_marquardt(fun, z0, (lo - theta0[free]) / scale, (hi - theta0[free]) / scale,
                                        max_iter=60)
    return theta_of(z), 0.5 * float(r @ r)


def set_drag_height(ctxs: list[Context], h: float) -> None:
    """The height above the CG at which the drag acts (VehicleConfig.drag_height_m), in these flights' models."""
    for c in ctxs:
        c.model.drag_height_m = float(h)


def _drag_height_step(ctxs: list[Context], theta: np.ndarray, h0: float, trim_block_s: float) -> float:
    """The drag height (m) that best fits the block-demeaned angular-acceleration residuals, theta held.

    The drag's moment is linear in its height (M = h e_z x F_B), so each residual is r(h) = r(h0) - (h - h0) g
    with g its change per metre: one linear least-squares step, clipped to [0, DRAG_HEIGHT_MAX_M].
    """
    num = den = 0.0
    for c in ctxs:
        chans = [ch for ch in ROT if ch in c.sigma]
        set_drag_height([c], h0)
        r0 = c.model.residuals(theta, chans)
        set_drag_height([c], h0 + DRAG_HEIGHT_STEP_M)
        r1 = c.model.residuals(theta, chans)
        set_drag_height([c], h0)
        for ch in chans:
            m = c.model.valid[ch]
            blocks = _blocks(c.model.times[ch][m], trim_block_s)
            w = c.model.weight[ch][m] / c.sigma[ch]
            a = _block_demeaned(r0[ch][m] * w, blocks)
            g = _block_demeaned((r0[ch][m] - r1[ch][m]) * w / DRAG_HEIGHT_STEP_M, blocks)
            num += float(g @ a)
            den += float(g @ g)
    if den <= 0.0:
        return h0
    return float(np.clip(h0 + num / den, 0.0, DRAG_HEIGHT_MAX_M))


def _joint_fit(ctxs: list[Context], effects: list[str], theta0: np.ndarray, trim_block_s: float = 0.0,
               drag_height_m: float | None = None) -> tuple[np.ndarray, float, float | None]:
    """Fit `effects` jointly over the flights; return the parameters, the full-band cost and the drag height.

    With trim_block_s > 0, in three stages: all effects on the full band (the rotors' relative gains from the
    static moment balance); then the rotation's dynamics (DYNAMICS) with each block's mean angular-acceleration
    residual removed, so that a slowly varying moment the model does not have (on NanoBench: below 0.6 Hz the
    commands' moment is 3-14 times the measured angular acceleration) cannot pass for a larger inertia or a
    faster motor; then the others again on the full band, the dynamics held.
    drag_height_m: None keeps the vehicle file's; a start value fits it with the dynamics (needs body_drag).
    """
    if drag_height_m is not None:
        set_drag_height(ctxs, drag_height_m)
    theta, cost = _fit_stage(ctxs, effects, theta0)
    dyn = [e for e in effects if e in DYNAMICS]
    if trim_block_s <= 0.0 or "inertia_error" not in dyn:
        return theta, cost, drag_height_m
    h = drag_height_m
    for _ in range(DRAG_HEIGHT_ROUNDS if (h is not None and "body_drag" in dyn) else 1):
        theta, _ = _fit_stage(ctxs, dyn, theta, trim_block_s)
        if h is not None and "body_drag" in dyn:
            h = _drag_height_step(ctxs, theta, h, trim_block_s)
            set_drag_height(ctxs, h)
    rest = [e for e in effects if e not in dyn]
    if rest:
        theta, _ = _fit_stage(ctxs, rest, theta)
    r = np.concatenate([c.fitter.vector(theta, [ch for ch in ctxs[0].vocab.channels(effects) if ch in c.sigma],
                                        c.model.valid) for c in ctxs])
    return theta, 0.5 * float(r @ r), h


def _joint_fit_task(ctxs: list[Context], flights: list[int], effects: list[str], theta0: np.ndarray,
                    trim_block_s: float, drag_height_m: float | None):
    """A task of the fit pool (parallel.py): `_joint_fit` on the flights of these indices of the shared contexts."""
    return _joint_fit([ctxs[j] for j in flights], effects, theta0, trim_block_s, drag_height_m)


def _at_bound(vb, theta: np.ndarray, effects: list[str]) -> list[str]:
    """Parameters the fit pushed onto a search bound: the data want more than the effect's range allows."""
    out = []
    for e in effects:
        sl = vb.slices[e]
        lo, hi, x = vb.lo[sl], vb.hi[sl], theta[sl]
        tol = 1e-3 * (hi - lo)
        out += [f"{e}.{n}" for n, xi, a, b, t in zip(vb.get(theta, e), x, lo, hi, tol) if xi <= a + t or xi >= b - t]
    return out


def _group_rms(ctx: Context, theta: np.ndarray) -> dict:
    res = ctx.model.residuals(theta, list(ctx.sigma))
    return {g: v for g, v in ctx.group_rms(res).items() if g in GROUPS}


YAW_GAUGE = ("the yaw channel measures reaction torque / jzz, not each alone; a fitted jzz above jxx + jyy is no "
             "rigid body's (jxx + jyy - jzz = 2 sum m z^2 >= 0), so the excess is the rotors' torque coefficient "
             "(the file's is for other propellers): jzz is held at the file's share of jxx + jyy and the torque "
             "curves scaled by held / fitted, which flies the same yaw")


def yaw_gauge(values: dict, vehicle) -> dict:
    """Resolve the yaw gauge (YAW_GAUGE) in place in values["inertia_error"]; return {} when the fitted inertia
    is a rigid body's, else {"torque_scale", "jzz_fitted_kgm2", "jzz_kgm2", "why"}."""
    J = values.get("inertia_error")
    if not J or J["jzz"] <= J["jxx"] + J["jyy"]:
        return {}
    share = vehicle.jzz_kgm2 / (vehicle.jxx_kgm2 + vehicle.jyy_kgm2)     # the file's jzz / (jxx + jyy)
    held = share * (J["jxx"] + J["jyy"])
    out = {"torque_scale": held / J["jzz"], "jzz_fitted_kgm2": J["jzz"], "jzz_kgm2": held, "why": YAW_GAUGE}
    J["jzz"] = held
    return out


@with_one_blas_thread      # as `qball` runs and as the pool's workers do, whatever BLAS the caller has
def calibrate(recs: list[Recording], vehicle_cfg=None, names: list[str] | None = None, effects=CALIBRATED,
              settings: DiagnosisSettings | None = None, progress=None, validate: list[Recording] | None = None,
              validate_names: list[str] | None = None, mass_kg: float | None = None,
              single_flight: bool = False, leave_one_out: bool = True, pool: FitPool | None = None) -> Calibration:
    """Fit the vehicle's own parameters on all flights together, then validate held out.

    With several flights, each is left out once (fitted on the others, evaluated on it).  `validate`: other
    flights of the same vehicle, never fitted, evaluated against the calibration on all of `recs`.
    mass_kg: the weighed mass (kg), held; default the vehicle file's (see GAUGE).
    single_flight: allow one flight and nothing to validate on (`qball tune` from one flight; its report says
    the identification is not validated out of sample).
    leave_one_out: False skips the refit per left-out flight (a caller that holds flights out itself, as
    bench/crazyflie_rotation_loo.py does; `validate` flights are still evaluated).
    pool: a FitPool (parallel.py) for the joint fit on all flights and the one per left-out flight, which are
    independent (each starts from the same point); None: one after the other in this process.  Same result.
    """
    say = progress or (lambda frac, msg: None)
    validate = validate or []
    if len(recs) < 2 and not validate and not (single_flight and recs):
        raise DiagnosisError("calibration needs at least two known-good flights (one is held out to validate), "
                             "or flights to validate on")
    cfg = load_vehicle_config(vehicle_cfg)
    if mass_kg is not None:
        cfg = apply_overrides(cfg, {"vehicle": {"mass_kg": float(mass_kg)}}, "mass_kg")
    st = settings or load_settings()
    names = names or [r.meta.get("file", f"flight {i + 1}") for i, r in enumerate(recs)]
    vnames = validate_names or [r.meta.get("file", f"validation flight {i + 1}") for i, r in enumerate(validate)]
    ctxs = _contexts(recs, names, cfg, st, say)
    first = {}
    if st.discovery.enabled:
        # physics the vocabulary lacks, found on the nominal residual before the joint fit can bend the vocabulary
        # around it (a damping moment would otherwise make the motors "faster"); flown in the model from here on
        first = calibration_discovery(ctxs, ctxs[0].vocab.nominal, st.discovery, outside_only=True,
                                      without=DRAG_FAMILIES if "body_drag" in effects else ())
        if first["terms"]:
            cfg = with_terms(cfg, first["terms"], "discovered terms")
            ctxs = _contexts(recs, names, cfg, st, say)
    vctxs = _contexts(validate, vnames, cfg, st, say) if validate else []
    vb = ctxs[0].vocab
    skipped = {}
    chosen = []
    for e in effects:
        why = [f"{n}: {c.untestable[e]}" for n, c in zip(names, ctxs) if e in c.untestable]
        if why:
            skipped[e] = "; ".join(why)
        else:
            chosen.append(e)
    if not chosen:
        raise DiagnosisError("none of the vehicle's parameters can be fitted from these flights: "
                             + "; ".join(f"{e} ({w})" for e, w in skipped.items()))
    th0 = vb.nominal.copy()
    for e in chosen:
        th0[vb.slices[e]] = vb.start[vb.slices[e]]
    k = thrust_scale_start(recs, cfg.vehicle) if "motor_gain_mismatch" in chosen else None
    if k is not None:
        sl = vb.slices["motor_gain_mismatch"]
        th0[sl] = np.clip(k - 1.0, vb.lo[sl], vb.hi[sl])
    say(0.35, f"fitting {len(chosen)} effects on {len(ctxs)} flights" + (", and on each set of the others" if
                                                                          len(ctxs) > 1 and leave_one_out else ""))
    tb = st.calibration.trim_block_s
    # a vehicle whose file puts its drag above the CG (a rotor plane) has that height calibrated with the dynamics
    h0 = cfg.vehicle.drag_height_m if (cfg.vehicle.drag_height_m > 0 and tb > 0 and "body_drag" in chosen) else None
    loo = len(ctxs) > 1 and leave_one_out
    subsets = [list(range(len(ctxs)))] + ([[j for j in range(len(ctxs)) if j != k] for k in range(len(ctxs))]
                                          if loo else [])
    pool = pool or IN_PROCESS
    fits = pool.map(_joint_fit_task, pool.share(ctxs), [(sub, chosen, th0, tb, h0) for sub in subsets])
    theta, cost, h = fits[0]
    if h is not None:         # the models as the fit on all flights left them (the left-out fits moved theirs)
        set_drag_height(ctxs, h)
    out = Calibration(chosen, skipped, {e: vb.get(theta, e) for e in chosen}, names, cost=cost,
                      held={} if "mass_error" in chosen else {"mass_kg": cfg.vehicle.mass_kg, "why": GAUGE},
                      at_bound=_at_bound(vb, theta, chosen))
    out.yaw = yaw_gauge(out.values, cfg.vehicle)
    if h is not None:
        out.vehicle["drag_height_m"] = h
        if h <= 0.0 or h >= DRAG_HEIGHT_MAX_M:
            out.at_bound.append("vehicle.drag_height_m")
    if st.discovery.enabled:      # physics the vocabulary lacks, on the calibrated residual (discovery.py)
        say(0.45, "discovering terms outside the vocabulary")
        out.discovered = merge_discoveries(first, calibration_discovery(ctxs, theta, st.discovery))
    if loo:
        for k, (name, ctx) in enumerate(zip(names, ctxs)):
            say(0.5 + 0.5 * k / len(ctxs), f"validating on {name} (fitted on the others)")
            th_k, _, h_k = fits[k + 1]
            set_drag_height([ctx], cfg.vehicle.drag_height_m)
            nom = _group_rms(ctx, vb.nominal)
            set_drag_height([ctx], h_k if h_k is not None else cfg.vehicle.drag_height_m)
            out.validation.append({"flight": name, "nominal": nom, "calibrated_on_others": _group_rms(ctx, th_k),
                                   "fitted_on_others": {e: vb.get(th_k, e) for e in chosen}})
    for name, ctx in zip(vnames, vctxs):
        set_drag_height([ctx], cfg.vehicle.drag_height_m)
        nom = _group_rms(ctx, vb.nominal)
        set_drag_height([ctx], h if h is not None else cfg.vehicle.drag_height_m)
        out.validation.append({"flight": name, "nominal": nom, "calibrated_on_others": _group_rms(ctx, theta),
                               "held_out": True})
    say(1.0, "done")
    return out


def _portable(path: Path) -> str:
    """A shipped config as a name relative to configs/vehicle/ (found from anywhere, sim.config); else as it is."""
    try:
        return str(Path(os.path.relpath(path, CONFIG_DIR / "vehicle"))) if path.is_relative_to(CONFIG_DIR) else str(path)
    except ValueError:
        return str(path)


def calibrated_vehicle(cal: Calibration, base_vehicle_file: str | Path, out: str | Path) -> list[Path]:
    """Write the calibrated vehicle file at `out` (and its sensors file beside it); return the paths written.

    Rotor thrust and torque curves are the base ones times (1 + d_i); bandwidths, idle, inertia and drag are the
    fitted values, the mass the held one; the motion-capture latency and the IMU offsets go to `<out stem>_sensors.yaml`.
    """
    out = Path(out)
    data = read_vehicle_yaml(base_vehicle_file)
    v = cal.values
    if "mass_error" in v:
        data["mass_kg"] = float(v["mass_error"]["mass_kg"])
    elif "mass_kg" in cal.held:
        data["mass_kg"] = float(cal.held["mass_kg"])
    if "inertia_error" in v:
        for a in ("jxx", "jyy", "jzz"):
            data[f"{a}_kgm2"] = float(v["inertia_error"][a])
    if cal.yaw:                   # the yaw gauge (yaw_gauge): the same torque / jzz with a rigid body's jzz
        for r in data["rotors"]:
            r["torque_nm"] = [float(c * cal.yaw["torque_scale"]) for c in r["torque_nm"]]
    if "motor_gain_mismatch" in v:
        d = per_rotor("d", v["motor_gain_mismatch"])
        for r, di in zip(data["rotors"], d):
            r["thrust_n"] = [float(c * (1.0 + di)) for c in r["thrust_n"]]
            r["torque_nm"] = [float(c * (1.0 + di)) for c in r["torque_nm"]]
    if "motor_lag_mismatch" in v:
        for r, w in zip(data["rotors"], per_rotor("omega", v["motor_lag_mismatch"])):
            r["bandwidth_rad_s"] = float(w)
    if "idle_offset" in v:
        data["idle"] = float(v["idle_offset"]["idle"])
    if "body_drag" in v:
        data["drag_xy_n_per_m_s"] = float(v["body_drag"]["kxy"])
        data["drag_z_n_per_m_s"] = float(v["body_drag"]["kz"])
    data.update({k: float(x) for k, x in cal.vehicle.items()})

    disc = cal.discovered or {}
    if disc.get("terms"):         # flown by sim/effects/discovered.py
        data["discovered"] = list(data.get("discovered") or []) + disc["terms"]
    written = []
    sensor_keys = {"mocap_latency", "gyro_bias", "accel_bias"} & set(v)
    if (sensor_keys or disc.get("lowpass_s")) and data.get("sensors_file"):
        sens = yaml.safe_load(Path(data["sensors_file"]).read_text())
        if "mocap_latency" in v:
            sens["mocap"]["latency_s"] = float(v["mocap_latency"]["delay_s"])
        for key, field_name in (("gyro_bias", "gyro_bias_rad_s"), ("accel_bias", "accel_bias_m_s2")):
            if key in v:
                sens["imu"][field_name] = [float(v[key][f"b{a}"]) for a in "xyz"]
        for sensor, lag in disc.get("lowpass_s", {}).items():
            sens["imu"]["gyro_lowpass_s" if sensor == "gyro" else "accel_lowpass_s"] = float(lag)
        spath = out.with_name(out.stem + "_sensors.yaml")
        spath.write_text(f"# Sensors of {data.get('name', 'the vehicle')} calibrated from {', '.join(cal.flights)}\n"
                         + yaml.safe_dump(sens, sort_keys=False))
        data["sensors_file"] = spath.name
        written.append(spath)
    for key in ("battery_file", "gains_file"):
        if data.get(key):
            data[key] = _portable(Path(data[key]))
    data["name"] = f"{data.get('name', 'vehicle')}_calibrated"
    header = (f"# {data['name']}: {Path(base_vehicle_file).name} calibrated from {len(cal.flights)} flights "
              f"({', '.join(cal.flights)}) by `qball calibrate`; fitted: {', '.join(cal.effects)}\n")
    if cal.yaw:
        header += (f"# yaw: fitted jzz {cal.yaw['jzz_fitted_kgm2']:.4g} kg m^2 is above jxx + jyy; held at "
                   f"{cal.yaw['jzz_kgm2']:.4g}, torque curves x {cal.yaw['torque_scale']:.3f} ({cal.yaw['why']})\n")
    out.write_text(header + yaml.safe_dump(data, sort_keys=False))
    written.insert(0, out)
    return written
