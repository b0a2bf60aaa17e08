"""`diagnose(recording, vehicle_cfg)`: locate, explain and show a sim-vs-real mismatch (diagnosis.md).

Pipeline: signals (signals.py) -> nominal-plus-effects model on the recorded
PWM (model.py) -> noise scale of every residual channel -> blocked
cross-validation and forward selection over the 14 effects (selection.py) ->
findings with parameters, one-std uncertainties, held-out RMSE before/after
and a sentence (summary.py) -> where the nominal model is wrong (locate.py) ->
the thesis' height mapping factors (heightmap.py) -> short-horizon replays of
the recorded PWM through the simulator, nominal and fitted (replay.py).

The result is the JSON of diagnosis.md (keys `recording`, `nominal`,
`mismatches`, `findings`, `unexplained_rmse`) plus more keys: `unexplained`,
`height_mapping`, `replay`, `selection`, `data`, `cross_validation`.
"""
from __future__ import annotations

import copy
import importlib
import math
import threading
import time
from pathlib import Path

import numpy as np

from sim.airframe import poly_solve

from sim.config import ConfigError, SimConfig, VehicleConfig, load_sim_config, read_yaml, validate
from sim.diagnosis.discovery import discover, flyable_terms, with_terms
from sim.diagnosis.effects import CHANNEL_INFO, CHANNELS, PHYSICS, Vocabulary
from sim.diagnosis.fitting import Fitter, noise_scales
from sim.diagnosis.heightmap import height_mapping
from sim.diagnosis.locate import find_mismatches
from sim.diagnosis.model import Model, _dilate
from sim.diagnosis.parallel import IN_PROCESS, FitPool, with_one_blas_thread
from sim.diagnosis.regimes import regime_variables
from sim.diagnosis.replay import run_replays
from sim.diagnosis.selection import CrossValidation, CVResult, ForwardSelection
from sim.diagnosis.settings import DiagnosisSettings, load_settings
from sim.diagnosis.signals import DiagnosisError, Signals, prepare
from sim.diagnosis.summary import sentence
from sim.recording import Recording

MIN_CHANNEL_ROWS = 30
HEADLINE_SHARE = 0.2   # a finding's headline signal carries at least this share of its held-out gain
GROUPS = {   # the nominal/unexplained summary metrics: name -> channels
    "acc_rmse": ("acc_x", "acc_y", "acc_z"),
    "ang_acc_rmse": ("ang_acc_x", "ang_acc_y", "ang_acc_z"),
    "gyro_vs_mocap_rmse": ("gyro_vs_mocap_x", "gyro_vs_mocap_y", "gyro_vs_mocap_z"),
    "acc_vs_mocap_rmse": ("acc_vs_mocap_x", "acc_vs_mocap_y", "acc_vs_mocap_z"),
    "height_rmse": ("mocap_z_vs_sonar",),
}
NEEDS_TEXT = {"mocap": "motion capture", "consistency": "both the IMU and the motion capture", "battery": "battery_v",
              "sonar": "sonar readings above its minimum range"}


# ------------------------------------------------------------------------------------------ config
def load_vehicle_config(cfg=None) -> SimConfig:
    """The nominal configuration: a SimConfig, a VehicleConfig, a path to either kind of YAML, or None (default)."""
    if cfg is None:
        return load_sim_config()
    if isinstance(cfg, SimConfig):
        return cfg
    base = load_sim_config()
    if isinstance(cfg, VehicleConfig):
        return validate(SimConfig, {**base.model_dump(), "vehicle": cfg.model_dump()}, "vehicle")
    path = Path(cfg)
    data = read_yaml(path)
    if "vehicle" in data:
        return load_sim_config(path)
    return load_sim_config(vehicle=path)      # a vehicle file brings its battery and sensors


# ------------------------------------------------------------------------------------------ pieces
class Context:
    """What one diagnosis run builds, kept for the report."""

    def __init__(self, rec: Recording, cfg: SimConfig, st: DiagnosisSettings, vocab: Vocabulary | None = None):
        """vocab: a Vocabulary of cfg to share (a calibration's flights: one vehicle, one parameter vector)."""
        self.rec, self.cfg, self.st = rec, cfg, st
        self.sig: Signals = prepare(rec, cfg, st)
        self.vocab = vocab if vocab is not None else Vocabulary(cfg)
        self.model = Model(self.sig, cfg, st, self.vocab, euler_lag=rec.meta.get("integrator") == "euler")
        res = self.model.residuals(self.vocab.nominal)
        res = {c: r for c, r in res.items() if self.model.valid[c].sum() >= MIN_CHANNEL_ROWS}
        if not res:
            raise DiagnosisError("no airborne data with motion measurements to compare with the model")
        f = st.filters
        lag = {c: (f.imu_window_s + 1.0 / f.physics_rate_hz) if c in PHYSICS
               else (f.consistency_window_s + 1.0 / f.consistency_rate_hz) for c in res}
        self.sigma = noise_scales(self.model.weighted(res), self.model.valid, self.model.times, lag)
        self.fitter = Fitter(self.model, self.vocab, self.sigma)
        self.cv = CrossValidation(self.model, self.fitter, st.selection)
        self.available, self.untestable = [], {}
        for name, e in self.vocab.effects.items():
            missing = [n for n in e.needs if not self.model.has[n]]
            chans = [c for c in e.channels if c in self.sigma]
            if missing:
                self.untestable[name] = "needs " + ", ".join(NEEDS_TEXT.get(n, n) for n in missing)
            elif not chans:
                self.untestable[name] = "none of its signals has data"
            else:
                self.available.append(name)

    def theta_from(self, effects: dict[str, dict[str, float]]) -> np.ndarray:
        th = self.vocab.nominal.copy()
        for name, p in effects.items():
            e = self.vocab[name]
            th[self.vocab.slices[name]] = [p[q.name] for q in e.params]
        return th

    def effects_of(self, theta: np.ndarray, names) -> dict:
        return {n: self.vocab.get(theta, n) for n in names}

    def heldout(self, fold_thetas: list[np.ndarray]) -> dict[str, np.ndarray]:
        """Cross-validated residuals from per-fold parameters (what CrossValidation.run computes)."""
        held = {c: np.zeros(len(self.model.times[c])) for c in self.sigma}
        for f, th in enumerate(fold_thetas):
            res = self.model.residuals(th, list(self.sigma))
            for c in self.sigma:
                m = self.cv.test[f][c]
                held[c][m] = res[c][m]
        return held

    def rms(self, res: dict[str, np.ndarray], channels) -> float | None:
        xs = [res[c][self.model.valid[c]] for c in channels if c in res]
        xs = [x for x in xs if len(x)]
        if not xs:
            return None
        x = np.concatenate(xs)
        return float(np.sqrt(np.mean(x * x)))

    def group_rms(self, res) -> dict:
        out = {}
        for g, ch in GROUPS.items():
            v = self.rms(res, ch)
            if v is not None:
                out[g] = v
        out["by_signal"] = {c: self.rms(res, [c]) for c in CHANNELS if c in res}
        return out

    def fold_of_time(self, t: float) -> int:
        b = int(np.clip(np.searchsorted(self.cv.edges, t, side="right") - 1, 0, self.cv.n_blocks - 1))
        return b % self.st.selection.folds


def _std(ctx: Context, cvr: CVResult, effect: str) -> np.ndarray:
    vb = ctx.vocab
    sl = vb.slices[effect]
    free = list(cvr.fit.free)
    pos = [free.index(i) for i in range(sl.start, sl.stop)]
    sw = cvr.fit.std[pos]
    ft = np.array([th[sl] for th in cvr.fold_thetas])
    k = len(ft)
    jk = np.sqrt((k - 1) / k * ((ft - ft.mean(axis=0)) ** 2).sum(axis=0))
    return np.maximum(sw, jk)


def _headline(own, gains, before, after, ch_index) -> str:
    """The finding's signal: of the channels carrying at least HEADLINE_SHARE of its gain, the best relative fit."""
    top = max(gains.values())
    cands = [c for c in own if gains[c] >= HEADLINE_SHARE * top] or own

    def rel(c):
        b = before.block_sse[:, ch_index[c]].sum()
        return gains[c] / b if b > 0 else 0.0
    return max(cands, key=rel)


def vehicle_context(cfg: SimConfig) -> dict:
    """The nominal vehicle's facts the effects' sentences quote (sim/effects/*.py `sentence`)."""
    v = cfg.vehicle
    af = v.airframe

    def hover_command(mass_kg: float) -> float:
        """The command one rotor needs to carry its share of mass_kg (the airframe's thrust curve)."""
        share = mass_kg * v.gravity_m_s2 / af.n
        return v.idle_command + float(np.mean([poly_solve(c, share, af.command_span) for c in af.thrust_poly]))

    return {"mass_kg": v.mass_kg, "g": v.gravity_m_s2, "hover_command": hover_command,
            "idle": v.idle_command, "omega": af.mean_bandwidth_rad_s, "command_span": v.pwm_max - v.pwm_min,
            "command_unit": v.command_unit,
            "rotor_names": [r.name.split(" ", 1)[-1] if r.name[:1].isdigit() else r.name for r in v.rotors],
            "J": (v.jxx_kgm2, v.jyy_kgm2, v.jzz_kgm2), "v_ref": cfg.battery.v_reference_v,
            "latency": cfg.sensors.mocap.latency_s, "rotor_h": v.rotor_plane_height_m,
            "weight_n": v.mass_kg * v.gravity_m_s2, "speed_m_s": 0.3}


def _summary_context(ctx: Context, mapping: dict) -> dict:
    cfg = ctx.cfg
    sig = ctx.sig
    air = ~sig.on_floor
    out = vehicle_context(cfg)
    if sig.mocap is not None:
        (vel,), ok = sig.mocap.at(sig.t, cfg.sensors.mocap.latency_s, [sig.mocap.vel])
        sp = np.hypot(vel[:, 0], vel[:, 1])[ok & air]
        if len(sp):
            out["speed_m_s"] = float(np.percentile(sp, 90))
    out["k_map"] = mapping.get("by_height_command") or mapping.get("bands")
    if sig.battery is not None and np.isfinite(sig.battery[air]).any():
        out["battery_v"] = float(np.nanmean(sig.battery[air]))
    return out


def _mocap_lag(ctx: Context, disc: dict, findings: list[dict], final_cv: CVResult) -> None:
    """With the gyro's lag behind the commands discovered, the motion capture's delay against the gyro (the
    consistency rows' delay, fitted or nominal) becomes its lag behind the commands: delay + gyro lag.  A fitted
    mocap_latency is then this relation, not a latency of its own: the sensor_lag entry replaces it."""
    gyro = next((e for e in disc["discovered"] if e["kind"] == "sensor_lag" and e["sensor"] == "gyro"), None)
    if gyro is None or not ctx.model.has["consistency"]:
        return
    vb = ctx.vocab
    d = float(final_cv.theta[vb.slices["mocap_latency"]][0])
    lag = d + gyro["lag_s"]
    f = next((x for x in findings if x["effect"] == "mocap_latency"), None)
    sig = f["signal"] if f is not None else "gyro_vs_mocap_x"
    rms = ctx.rms(final_cv.heldout, [sig])
    held = {"rmse_before": f["rmse_before"], "rmse_after": f["rmse_after"]} if f else \
        {"rmse_before": rms, "rmse_after": rms}
    side = "behind" if d >= 0 else "ahead of"
    disc["discovered"].append({
        "kind": "sensor_lag", "signal": sig, "sensor": "mocap", "lag_s": lag, "lag_std_s": gyro["lag_std_s"],
        "lag_vs_gyro_s": d, "terms": [{"feature": "delay_vs_gyro", "coefficient": d, "std": gyro["lag_std_s"]}],
        "physics": (f"the motion capture is {1000 * abs(d):.1f} ms {side} the gyro and so {1000 * lag:.1f} ms behind "
                    f"the commands (the gyro itself is {1000 * gyro['lag_s']:.1f} ms behind them)"),
        "held_out": held})
    if f is not None:
        disc["removed"].append("mocap_latency")
        disc["superseded"].append({"effect": "mocap_latency", "parameters": f["parameters"], "by": ["gyro lag"],
                                   "reason": "the fitted delay is the motion capture's against a gyro that lags the "
                                             "commands, not a latency of its own"})


def _verdict(outside, left, anomalies, findings, disc) -> str:
    """clean | explained | unexplained.  Discovered entries explain the residual windows on their signals and the
    implausible fits of effects acting on them."""
    covered = {e["signal"] for e in disc["discovered"]}
    for e in disc["discovered"]:
        if e["kind"] == "transient":
            covered |= {"ang_acc_x", "ang_acc_y", "ang_acc_z", "acc_z"}
        if e["kind"] == "sensor_lag":
            covered |= ({"ang_acc_x", "ang_acc_y", "ang_acc_z", "gyro_vs_mocap_x", "gyro_vs_mocap_y", "gyro_vs_mocap_z"}
                        if e["sensor"] != "accel" else {"acc_x", "acc_y", "acc_z", "acc_vs_mocap_x", "acc_vs_mocap_y",
                                                        "acc_vs_mocap_z"})
    if covered:
        from sim.effects import REGISTRY
        outside = [o for o in outside if not set(REGISTRY[o["effect"]].channels) & covered]
        left = [m for m in left if m["signal"] not in covered]
    if outside or left or anomalies or disc["unnamed"]:
        return "unexplained"
    return "explained" if findings or disc["discovered"] else "clean"


def _clean(x):
    """JSON-safe: floats rounded sensibly, NaN/inf as None, numpy types unwrapped."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items() if not str(k).startswith("_")}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        x = float(x)
        return round(x, 6 - int(math.floor(math.log10(abs(x)))) if x != 0 else 0) if math.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    return x


def replay_fitted(model: Model, vb: Vocabulary, theta_for_start, names, st) -> dict:
    """The replays with the fitted effects; a fitted value the simulator's configuration refuses is said in
    words ({"refused": reason}) instead of ending the diagnosis (the findings stand without their replay)."""
    try:
        return run_replays(model, vb, theta_for_start, names, st)
    except ConfigError as e:
        return {"refused": f"the fitted model cannot be flown through the simulator: {e}"}


# ------------------------------------------------------------------------------------------ entry
@with_one_blas_thread      # as `qball` runs and as the pool's workers do, whatever BLAS the caller has
def diagnose(recording: Recording, vehicle_cfg=None, progress=None, settings: DiagnosisSettings | None = None,
             name: str | None = None, pool: FitPool | None = None) -> dict:
    """Diagnose one recording against the nominal model; the JSON of diagnosis.md as a dict.

    Parameters
    ----------
    recording : Recording
        The flight (its `true_` columns are dropped here: the diagnosis sees what a real log has).
    vehicle_cfg : SimConfig or VehicleConfig or str or Path, optional
        The vehicle it flew: a config, a vehicle YAML path, or None for the default Qball-X4.
    progress : callable, optional
        `progress(fraction, message)`, called as the work proceeds.
    settings : DiagnosisSettings, optional
        The diagnosis' settings; None reads `configs/diagnosis/diagnosis.yaml`.
    name : str, optional
        The result's `recording` (default: the recording's `file` or `mission` metadata).
    pool : FitPool, optional
        Worker processes for the forward selection's candidate and fold fits (sim/diagnosis/parallel.py);
        None: all in this process (what the station's own analysis workers do).  The result is the same.

    Returns
    -------
    dict
        The result as docs/spec/diagnosis.md describes it (verdict, findings with their values and
        uncertainty, mismatch windows, discovered terms, timings).

    Raises
    ------
    DiagnosisError
        A ValueError with a one-line reason when the recording cannot be used.
    """
    t_start = time.perf_counter()
    say = progress or (lambda frac, msg: None)
    cfg = load_vehicle_config(vehicle_cfg)
    st = settings or load_settings()
    rec = recording.without_truth()
    say(0.0, "preparing signals")
    ctx = Context(rec, cfg, st)
    vb, model = ctx.vocab, ctx.model

    if pool is not None and pool.parallel and st.discovery.enabled:
        # the discovery's regressions (sklearn, about a second of imports) load while this process only waits
        # for the pool's fits
        threading.Thread(target=importlib.import_module, args=("sklearn.linear_model",), daemon=True).start()
    fs = ForwardSelection(model, vb, ctx.fitter, ctx.cv, st.selection, ctx.available,
                          progress=lambda f, m: say(0.05 + 0.8 * f, m), pool=pool or IN_PROCESS)
    chosen, nominal_cv, final_cv = fs.run()
    say(0.86, "locating mismatches")

    # ---------------------------------------------------------------- findings
    names = [c.effect for c in chosen]
    fitted_hs = vb.get(final_cv.theta, "mocap_height_scale") if "mocap_height_scale" in names else None
    mapping = height_mapping(rec, ctx.sig, float(final_cv.theta[vb.slices["mocap_latency"]][0]), fitted_hs)
    sctx = _summary_context(ctx, mapping)
    findings = []
    ch_index = {c: j for j, c in enumerate(ctx.cv.channels)}
    for k, cand in enumerate(chosen):
        before = chosen[k - 1].cv if k else nominal_cv
        after = cand.cv
        e = cand.effect
        own = [c for c in vb[e].channels if c in ch_index]
        gains = {c: before.block_sse[:, ch_index[c]].sum() - after.block_sse[:, ch_index[c]].sum() for c in own}
        head = _headline(own, gains, before, after, ch_index)
        params = vb.get(final_cv.theta, e)
        std = dict(zip(params, _std(ctx, final_cv, e)))
        by_signal = {c: {"rmse_before": ctx.rms(before.heldout, [c]), "rmse_after": ctx.rms(after.heldout, [c])}
                     for c in own}
        findings.append({
            "effect": e,
            "parameters": params,
            "uncertainty": std,
            "rmse_before": ctx.rms(before.heldout, [head]),
            "rmse_after": ctx.rms(after.heldout, [head]),
            "signal": head,
            "unit": CHANNEL_INFO[head][1],
            "summary": sentence(e, params, std, sctx, cand.ties, cand.tie_details, st.selection.tie_z),
            "nominal_parameters": vb.get(vb.nominal, e),
            "indistinguishable_from": cand.ties,
            "alternatives": cand.tie_details,
            "held_out_gain": cand.relative_gain,
            "held_out_z": cand.z,
            "parameter_z": cand.parameter_z,
            "rmse_by_signal": by_signal,
            "cv_fold_parameters": [ctx.effects_of(th, names[:k + 1]) for th in after.fold_thetas],
        })

    # ---------------------------------------------------------------- discovery: physics the vocabulary lacks
    disc = {"discovered": [], "unnamed": [], "superseded": [], "removed": [], "vocabulary_like": []}
    if st.discovery.enabled:
        say(0.87, "discovering terms outside the vocabulary")
        disc = discover(ctx, names, final_cv, st.discovery, st.selection.tie_fraction)
        _mocap_lag(ctx, disc, findings, final_cv)
        if disc["removed"]:
            findings = [f for f in findings if f["effect"] not in disc["removed"]]

    # ---------------------------------------------------------------- locate, replay
    delay = float(final_cv.theta[vb.slices["mocap_latency"]][0])
    sc, off = final_cv.theta[vb.slices["mocap_height_scale"]]
    regimes = regime_variables(ctx.sig, delay, float(sc), float(off))
    air_t = ctx.sig.t[~ctx.sig.on_floor]
    nom_res = {c: nominal_cv.heldout[c] for c in ctx.sigma}
    mismatches = find_mismatches(model.times, model.valid, nom_res, model.weight, ctx.sigma, regimes, ctx.sig.t,
                                 air_t, st.locate)
    # what the findings leave: the held-out residual of the final model in flight (on the floor, contact forces
    # and the landing gear's rocking are not the model's to explain), located the same way
    flying = ~_dilate(ctx.sig.on_floor, int(round((st.guards.floor_guard_s + 0.5) / ctx.sig.dt)))
    air_valid = {c: model.valid[c] & flying[np.clip(np.searchsorted(ctx.sig.t, model.times[c]), 0,
                                                    len(ctx.sig.t) - 1)] for c in ctx.sigma}
    left = find_mismatches(model.times, air_valid, {c: final_cv.heldout[c] for c in ctx.sigma}, model.weight,
                           ctx.sigma, regimes, ctx.sig.t, air_t, st.locate)
    say(0.92, "replaying the recorded PWM")
    rep_nom = run_replays(model, vb, lambda t: vb.nominal, [], st.replay)
    kept = [n for n in names if n not in disc["removed"]]
    fold_kept = [ctx.theta_from(ctx.effects_of(th, kept)) for th in final_cv.fold_thetas]
    rep_fit = replay_fitted(model, vb, lambda t: fold_kept[ctx.fold_of_time(t)], kept, st.replay) \
        if kept else rep_nom
    # the replay again with the discovered terms flown by the simulator (sim/effects/discovered.py)
    flown = flyable_terms(disc["discovered"])
    if flown and "refused" not in rep_fit:
        say(0.95, "replaying with the discovered terms")
        m2 = copy.copy(model)
        m2.cfg = with_terms(cfg, flown, "discovered terms")
        disc_replay = {"before": rep_fit, "after": replay_fitted(m2, vb, lambda t: fold_kept[ctx.fold_of_time(t)],
                                                                kept, st.replay), "terms": flown}
    else:
        disc_replay = None

    nominal = ctx.group_rms(nominal_cv.heldout)
    nominal["noise"] = ctx.sigma
    nominal["replay"] = rep_nom
    unexplained = ctx.group_rms(final_cv.heldout)
    unexplained["replay"] = rep_fit
    sig = ctx.sig
    result = {
        "recording": name or rec.meta.get("file") or rec.meta.get("mission") or "recording",
        "nominal": nominal,
        "mismatches": mismatches,
        "findings": findings,
        "unexplained_rmse": unexplained.get("acc_rmse", unexplained.get("ang_acc_rmse")),
        "unexplained": unexplained,
        "height_mapping": mapping,
        "selection": {"steps": fs.steps, "available": ctx.available, "untestable": ctx.untestable},
        # open world: fits that would need implausible parameters, or hurt another signal, and residuals left
        "outside_vocabulary": fs.outside,
        "unexplained_mismatches": left,
        "discovered": disc["discovered"],
        "discovery": {"enabled": st.discovery.enabled, "unnamed": disc["unnamed"], "superseded": disc["superseded"],
                      "vocabulary_like": disc.get("vocabulary_like", []), "replay": disc_replay,
                      "vehicle_terms": flown},
        "verdict": _verdict(fs.outside, left, ctx.sig.anomalies, findings, disc),
        "data": {"duration_s": float(sum(sig.t[b - 1] - sig.t[a] for a, b in sig.grid.segments)),
                 "segments": len(sig.grid.segments), "rate_hz": 1.0 / sig.dt,
                 "airborne_s": float((~sig.on_floor).sum() * sig.dt),
                 "physics_rows": int(len(model.p_rows)), "consistency_rows": int(len(model.c_t)),
                 "mocap_samples": int(len(sig.mocap)) if sig.mocap is not None else 0,
                 "floor_level_m": sig.floor_level, "notes": sig.notes, "anomalies": sig.anomalies,
                 "vehicle": cfg.vehicle.name},
        "cross_validation": {"blocks": ctx.cv.n_blocks, "folds": st.selection.folds,
                             "fold_parameters": [ctx.effects_of(th, names) for th in final_cv.fold_thetas]},
    }
    result["wall_time_s"] = time.perf_counter() - t_start
    say(1.0, "done")
    return _clean(result)

