"""Discovery: name the physics the vocabulary lacks (diagnosis.md "Discovered physics").

After the vocabulary's forward selection, the held-out residual of every
physics signal (acc_x..z, ang_acc_x..z) is regressed on the feature library
(sim/diagnosis/features.py) by orthogonal matching pursuit (scikit-learn's
OrthogonalMatchingPursuitCV), the number of terms chosen by cross-validation
over the selection's own time-block folds (with their guards).  The chosen
terms are then checked on held-out data as the vocabulary's effects are
(selection.py): refitted by least squares on each fold's training rows and
scored on its held-out blocks against an intercept-only baseline, a term is
kept only if the signal's held-out squared error falls by `min_relative_gain`,
consistently over the blocks, each term pays `parameter_penalty` and its
coefficient is `min_parameter_z` standard deviations (fold jackknife) from
zero.  A kept term with a physical reading whose normalised coefficient lies
in its plausible range is an entry of `discovered` (kind `term`, or
`sensor_lag` for the IMU operators); one without is listed as `unnamed`.

Precedence: a vocabulary finding is replaced by discovered terms when, with
the finding removed, terms outside the vocabulary explain its signals at least
as well and the finding sits on a search bound or outside its plausible range,
or the terms need no more parameters than it, or they explain significantly
better.  Transients: recurring windows where one rotor's thrust drops are
found from the residual of the rotor-sensitive signals (`transients`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim.diagnosis.effects import PHYSICS
from sim.diagnosis.kernels import first_order_filter
from sim.diagnosis.features import AXIS_WORD, Library, Reading, build_library, candidates, family, reading_of
from sim.diagnosis.selection import _consistency_z, _paired_z
from sim.diagnosis.settings import Discovery

ROTOR_SIGNALS = ("ang_acc_x", "ang_acc_y", "ang_acc_z", "acc_z")   # where a rotor's thrust shows
FLOOR_MARGIN_S = 0.5      # beyond the floor guard, as the unexplained mismatches (pipeline.py)


@dataclass
class SignalFit:
    """The validated terms of one signal."""

    signal: str
    features: list[str]
    coef: np.ndarray
    std: np.ndarray
    heldout_pred: np.ndarray         # on the signal's valid rows
    y: np.ndarray                    # the residual on those rows
    block_before: np.ndarray         # (blocks,) normalised held-out SSE of the residual (intercept only)
    block_after: np.ndarray
    rmse_before: float
    rmse_after: float
    relative_gain: float
    z: float
    readings: list[Reading | None] = field(default_factory=list)
    plausible: list[bool] = field(default_factory=list)
    normalised: list[float] = field(default_factory=list)


class Discoverer:
    """The discovery stage on one diagnosis Context (pipeline.py)."""

    def __init__(self, ctx, st: Discovery, theta: np.ndarray):
        self.ctx, self.st = ctx, st
        self.model, self.cv = ctx.model, ctx.cv
        self.lib: Library = build_library(ctx.model, theta)
        q = ctx.vocab.quantities(theta)
        self.J, self.m, self.g = q.inertia_kgm2, q.mass_kg, ctx.cfg.vehicle.gravity_m_s2
        self.signals = [c for c in PHYSICS if c in ctx.sigma and self.model.valid[c].sum() > 0]
        self.exclude: np.ndarray | None = None     # physics rows left out (a transient's windows)
        # in flight only: near the floor, contact forces and the landing gear's rocking are not physics to name
        sig = ctx.sig
        from sim.diagnosis.model import _dilate
        flying = ~_dilate(sig.on_floor, int(round((ctx.st.guards.floor_guard_s + FLOOR_MARGIN_S) / sig.dt)))
        self.flying = flying[self.model.p_rows]

    # ------------------------------------------------------------------------------ one signal
    def _rows(self, c: str) -> np.ndarray:
        v = self.model.valid[c] & self.lib.ok & self.flying
        return v & ~self.exclude if self.exclude is not None else v

    def _splits(self, c: str, v: np.ndarray):
        idx = np.flatnonzero(v)
        pos = -np.ones(len(v), int)
        pos[idx] = np.arange(len(idx))
        out = []
        for f in range(len(self.cv.train)):
            tr = pos[self.cv.train[f][c] & v]
            te = pos[self.cv.test[f][c] & v]
            if len(tr) > 10 and len(te) > 0:
                out.append((tr, te))
        return out

    def _heldout(self, X: np.ndarray, y: np.ndarray, splits) -> tuple[np.ndarray, list[np.ndarray]]:
        from sklearn.linear_model import LinearRegression     # 1-2 s of imports, paid when the stage runs

        pred = np.zeros(len(y))
        coefs = []
        for tr, te in splits:
            if X.shape[1]:
                lr = LinearRegression().fit(X[tr], y[tr])
                pred[te] = lr.predict(X[te])
                coefs.append(lr.coef_)
            else:
                pred[te] = y[tr].mean()
        return pred, coefs

    def _blocks(self, c: str, v: np.ndarray, r: np.ndarray) -> np.ndarray:
        out = np.zeros(self.cv.n_blocks)
        w = self.model.weight[c][v] / self.ctx.sigma[c]
        np.add.at(out, self.cv.block[c][v], (r * w) ** 2)
        return out

    def fit_signal(self, c: str, resid: np.ndarray, allowed=None) -> SignalFit | None:
        """Sparse regression of one signal's held-out residual, validated on held-out blocks; None: nothing kept."""
        from sklearn.linear_model import LinearRegression, OrthogonalMatchingPursuitCV

        st = self.st
        v = self._rows(c)
        if v.sum() < 50:
            return None
        y = resid[v]
        names = [n for n in candidates(self.lib, c) if allowed is None or n in allowed]
        X = self.lib.columns(names)[v]
        sd = X.std(axis=0)
        keep = sd > 1e-12
        names = [n for n, k in zip(names, keep) if k]
        X = X[:, keep]
        Xs = (X - X.mean(axis=0)) / X.std(axis=0)
        splits = self._splits(c, v)
        if len(splits) < 2 or not names:
            return None
        if len(names) > 1:
            omp = OrthogonalMatchingPursuitCV(cv=splits, max_iter=min(st.max_terms, len(names)), fit_intercept=True)
            omp.fit(Xs, y)
            support = [int(i) for i in np.flatnonzero(omp.coef_)]
        else:                 # one feature (a refit on the plausible terms): it is the support
            support = [0]
        # the baseline: the residual as it is, or its fold means if they fit better (a constant is no term)
        base_pred, _ = self._heldout(Xs[:, []], y, splits)
        base_b = self._blocks(c, v, y - base_pred)
        raw_b = self._blocks(c, v, y)
        if raw_b.sum() < base_b.sum():
            base_b = raw_b

        def gain_of(sup):
            pred, _ = self._heldout(Xs[:, sup], y, splits)
            return float((base_b - self._blocks(c, v, y - pred)).sum())

        # backward pruning: every term must pay for itself on held-out data (the penalty, and a share of the
        # signal's error), and its coefficient must stand out of its fold-to-fold spread
        scale_all = X.std(axis=0)
        min_gain = max(st.parameter_penalty, st.min_term_share * float(base_b.sum()))

        def coefs(sup):
            pred, fc = self._heldout(Xs[:, sup], y, splits)
            full = LinearRegression().fit(Xs[:, sup], y)
            fc = np.array(fc) / scale_all[sup]
            k = len(fc)
            sd = np.sqrt((k - 1) / k * ((fc - fc.mean(axis=0)) ** 2).sum(axis=0))
            return full.coef_ / scale_all[sup], sd, pred

        while support:
            g_all = gain_of(support)
            drops = [(g_all - gain_of([j for j in support if j != i]), i) for i in support]
            worth, worst = min(drops)
            if worth < min_gain:
                support.remove(worst)
                continue
            cf, sd, _ = coefs(support)
            pz = np.abs(cf) / np.maximum(sd, 1e-300)
            if pz.min() < st.min_parameter_z:
                support.remove(support[int(np.argmin(pz))])
                continue
            break
        if not support:
            return None
        coef, std, pred = coefs(support)
        after_b = self._blocks(c, v, y - pred)
        gain_b = base_b - after_b
        gain = float(gain_b.sum())
        rel = gain / float(base_b.sum()) if base_b.sum() > 0 else 0.0
        z = _consistency_z(gain_b)
        if gain <= st.parameter_penalty * len(support) or rel < st.min_relative_gain or z < st.min_block_z:
            return None
        feats = [names[i] for i in support]
        fit = SignalFit(c, feats, coef, std, pred, y, base_b, after_b, float(np.sqrt(np.mean(y * y))),
                        float(np.sqrt(np.mean((y - pred) ** 2))), rel, z)
        for f_, cf in zip(feats, coef):
            rd = reading_of(f_, c)
            fit.readings.append(rd)
            nv = cf * self._normaliser(rd, c, f_) if rd is not None else float("nan")
            fit.normalised.append(nv)
            fit.plausible.append(rd is not None and rd.plausible[0] <= nv <= rd.plausible[1])
        return fit

    def _normaliser(self, rd: Reading, c: str, feature: str) -> float:
        if rd.normaliser == "weight":
            return self.m * self.g
        if rd.normaliser == "g":
            return 1.0 / self.g
        if rd.normaliser == "sensitivity":
            s = self.lib.sensitivity.get((c, feature), 0.0)
            return 1.0 / s if s != 0 else float("inf")
        return 1.0

    def _physical(self, rd: Reading, c: str, coef: float, std: float) -> tuple[float, float]:
        a = "xyz".index(c[-1])
        if rd.physical == "inertia":
            return coef * self.J[a], std * self.J[a]
        if rd.physical == "mass":
            return coef * self.m, std * self.m
        if rd.physical == "lag":
            return -coef, std
        return coef, std

    # ------------------------------------------------------------------------------ all signals
    def run(self, heldout: dict[str, np.ndarray], signals=None, allowed=None) -> dict[str, SignalFit]:
        out = {}
        for c in signals or self.signals:
            if c in heldout and c in self.signals:
                f = self.fit_signal(c, heldout[c], allowed)
                if f is not None:
                    out[c] = f
        return out

    def entries(self, fits: dict[str, SignalFit]) -> tuple[list[dict], list[dict]]:
        """(discovered entries of the JSON contract, unnamed terms)."""
        disc, unnamed, lags = [], [], {"gyro": [], "accel": []}
        vocab_like = self.vocabulary_like = []
        for c, f in fits.items():
            terms, words = [], []
            for feat, cf, sd, rd, ok, nv in zip(f.features, f.coef, f.std, f.readings, f.plausible, f.normalised):
                t = {"feature": feat, "coefficient": float(cf), "std": float(sd)}
                if rd is not None and ok and rd.vocabulary:
                    vocab_like.append({"signal": c, **t, "reading": rd.words.format(
                        axis=AXIS_WORD[c[-1]] if c.startswith("ang") else f"{c[-1]}-axis",
                        rotor=feat.split("_")[-1]), "normalised": nv})
                    continue
                if rd is None or not ok:
                    unnamed.append({"signal": c, **t, "reason": "no physical reading on this signal" if rd is None
                                    else f"normalised coefficient {nv:.3g} outside the plausible "
                                         f"[{rd.plausible[0]:g}, {rd.plausible[1]:g}]"})
                    continue
                if rd.kind == "sensor_lag":
                    lags["gyro" if c.startswith("ang") else "accel"].append((c, t, f))
                    continue
                val, vsd = self._physical(rd, c, cf, sd)
                rotor = feat.split("_")[1] if feat.startswith("thrust_") and feat[7:].isdigit() else ""
                text = rd.words.format(axis=AXIS_WORD[c[-1]] if c.startswith("ang") else f"{c[-1]}-axis", rotor=rotor)
                phys = {"value": val, "std": vsd, "unit": rd.unit}
                if rd.normaliser == "weight":      # a thrust-proportional term: its value at hover thrust too
                    w = self.m * self.g
                    phys.update({"at_hover": val * w, "at_hover_std": vsd * w,
                                 "at_hover_unit": rd.unit.replace(" per N of thrust", "").replace(" per N", "")})
                    text += f", {val * w:.3g} ± {vsd * w:.2g} {phys['at_hover_unit']} at hover thrust"
                words.append(f"{text} ({val:.3g} ± {vsd:.2g} {rd.unit})" if rd.physical != "fraction"
                             else f"{text} ({100 * nv:+.0f} % of the nominal)")
                terms.append({**t, "physical": phys, "vocabulary": rd.vocabulary})
            if terms:
                disc.append(self._entry("term", c, terms, "; ".join(words), f))
        for sensor, items in lags.items():
            first = [it for it in items if "jerk" in it[1]["feature"]]
            if not first:      # a second-order term alone is no lag estimate
                unnamed += [{"signal": c, **t, "reason": "a low-pass's second-order term without its lag"}
                            for c, t, _ in items]
                continue
            lag = np.array([-t["coefficient"] for _, t, _ in first])
            sd = np.array([max(t["std"], 1e-9) for _, t, _ in first])
            w = 1.0 / sd ** 2
            lag_s, lag_sd = float((w * lag).sum() / w.sum()), float(np.sqrt(1.0 / w.sum()))
            lag_linear = lag_s
            if lag_s > 0:            # behind: the first-order low-pass itself, fitted to the same residuals
                lag_s = self._lowpass(first, lag_s)
            c, _, f = max(first, key=lambda it: it[2].relative_gain)
            what = "gyro" if sensor == "gyro" else "accelerometer"
            sign = "behind" if lag_s > 0 else "ahead of"
            e = self._entry("sensor_lag", c, [t for _, t, _ in items],
                            f"the {what} is {1000 * abs(lag_s):.1f} ± {1000 * lag_sd:.1f} ms {sign} the commands "
                            f"(an onboard low-pass or delay; seen on {', '.join(ci for ci, _, _ in items)})", f)
            e.update({"sensor": sensor, "lag_s": lag_s, "lag_std_s": lag_sd, "lag_linear_s": lag_linear})
            disc.append(e)
        return disc, unnamed

    def _lowpass(self, items, start: float) -> float:
        """The time constant of a first-order low-pass on the log grid (y_k = y_k-1 + a (x_k - y_k-1),
        a = 1 - exp(-dt / tau)) that, applied to the model's signal, best explains the residuals of `items`'
        signals: r = LP_tau(model) - model.  Signals without a model on the grid keep the linear estimate."""
        from scipy.optimize import minimize_scalar

        grid = self.lib.model_grid
        work = []
        for c, _, f in items:
            G = grid["ang_acc"][:, "xyz".index(c[-1])] if c.startswith("ang_acc_") else \
                (grid["acc_z"] if c == "acc_z" else None)
            if G is not None:
                work.append((G, self.model.p_rows[self._rows(c)], f.y))
        if not work:
            return start

        lp = self._lp

        def sse(tau):
            return sum(float(((y - (lp(G, tau) - G)[idx]) ** 2).sum()) for G, idx, y in work)

        hi = self.st_lag_max
        r = minimize_scalar(sse, bounds=(1e-4, hi), method="bounded", options={"xatol": 1e-5})
        return float(r.x) if r.success and r.fun < sse(1e-4) else start

    st_lag_max = 0.1      # s: the plausible range of the lag readings (features.py)

    def _lp(self, x: np.ndarray, tau: float) -> np.ndarray:
        sig = self.model.sig
        a = 1.0 - np.exp(-sig.dt / tau)
        out = np.empty_like(x)
        for i0, i1 in sig.grid.segments:
            seg = x[i0:i1]
            # lfilter([a], [1, a - 1], seg, zi=[(1 - a) seg[0]]): its b padded to [a, 0]
            out[i0:i1] = first_order_filter(a, 0.0, a - 1.0, seg, (1.0 - a) * seg[0])
        return out

    def lowpass_prediction(self, sensor: str, tau: float) -> dict[str, np.ndarray]:
        """What a sensor behind a low-pass tau leaves in the residuals it feeds, at all physics rows."""
        grid, rows = self.lib.model_grid, self.model.p_rows
        if sensor == "gyro":
            return {f"ang_acc_{a}": (self._lp(grid["ang_acc"][:, i], tau) - grid["ang_acc"][:, i])[rows]
                    for i, a in enumerate("xyz")}
        return {"acc_z": (self._lp(grid["acc_z"], tau) - grid["acc_z"])[rows]}

    def _entry(self, kind: str, c: str, terms: list[dict], physics: str, f: SignalFit) -> dict:
        t = self.model.times[c][self._rows(c)]
        return {"kind": kind, "signal": c, "terms": terms, "physics": physics,
                "held_out": {"rmse_before": f.rmse_before, "rmse_after": f.rmse_after},
                "held_out_gain": f.relative_gain, "held_out_z": f.z,
                "plot": plot_series(t, f.y, f.y - f.heldout_pred, self.st.plot_points)}


def outside_vocabulary(entry: dict) -> bool:
    """Every term of the entry has a reading no vocabulary effect has."""
    return all(not t.get("vocabulary", False) for t in entry["terms"])


# forces along the body velocity: with a near-constant thrust (a hover, a slow flight) the same force as the
# vocabulary's body_drag, so not searched for before a calibration that fits body_drag itself
DRAG_FAMILIES = ("vel_b", "thrust_total*vel_b")


# a vocabulary effect -> the term families that are its own physics in other words
SAME_PHYSICS = {"body_drag": DRAG_FAMILIES}


def _same_physics(effect: str, fits: dict[str, SignalFit]) -> bool:
    """Every term of `fits` reads as `effect`'s own physics (SAME_PHYSICS)."""
    fams = SAME_PHYSICS.get(effect, ())
    return bool(fits) and all(family(f_, c)[0] in fams for c, fit in fits.items() for f_ in fit.features)


def precedence_wins(disc_fits: dict[str, SignalFit], without_blocks: dict[str, np.ndarray],
                    final_blocks: dict[str, np.ndarray], weak: bool, st: Discovery,
                    tie_fraction: float) -> tuple[bool, str]:
    """Do discovered terms (fitted with a finding removed) beat the finding on all its signals?

    The vocabulary's finding stands unless it is weak (on a search bound or implausible: then terms that
    explain its signals at least as well win) or the terms are better by `precedence_z` standard errors; a
    plausible finding is not given up for a tie (a hover's body drag and a thrust x velocity term are the
    same force there, and the vocabulary's name is the one the lab knows).

    disc_fits: the terms per signal; without_blocks / final_blocks: per signal of the finding, the held-out
    block SSE without the finding (no terms) and with it.
    """
    if not disc_fits:
        return False, ""
    a = sum(disc_fits[c].block_after if c in disc_fits else without_blocks[c] for c in final_blocks)
    b = sum(final_blocks.values())
    if a.sum() > (1.0 + tie_fraction) * b.sum():
        return False, ""
    if weak:
        return True, "the finding sits on a search bound or outside its plausible range"
    z = _paired_z(b, a)
    if z >= st.precedence_z:
        return True, f"the terms explain its signals better (z = {z:.1f})"
    return False, ""


# ------------------------------------------------------------------------------------------ transients
def transients(ctx, heldout: dict[str, np.ndarray], theta: np.ndarray, st: Discovery) -> dict | None:
    """Recurring windows where one rotor loses thrust, from the residual of the rotor-sensitive signals.

    A rotor i whose thrust falls by a fraction s(t) leaves r_c(t) = -s(t) F_i(t) S_ci on every signal c
    (S_ci the nominal sensitivity of c to rotor i's thrust).  s_i(t) is estimated by weighted least squares
    over the signals, averaged over `smooth_s`; windows are where it stays above `threshold_z` of its robust
    noise; the rotor is the one whose windows explain most.  The size of each window is its own least-squares
    loss; held out, each window is predicted with the mean size of the other windows.
    """
    tr = st.transients
    model = ctx.model
    chans = [c for c in ROTOR_SIGNALS if c in heldout and c in ctx.sigma]
    if len(chans) < 2:
        return None
    lib = build_library(model, theta)
    v = np.all([model.valid[c] for c in chans], axis=0)
    t = model.p_t
    n_rot = model.cfg.vehicle.n_rotors
    q = ctx.vocab.quantities(theta)
    F, _, _ = model.thrusts(q)
    dt_row = float(np.median(np.diff(t))) if len(t) > 1 else model.sig.dt
    k = max(1, int(round(tr.smooth_s / dt_row)))
    best = None
    for i in range(n_rot):
        G = np.column_stack([-F[:, i] * lib.sensitivity.get((c, f"thrust_{i + 1}"), 0.0) / ctx.sigma[c] for c in chans])
        Rn = np.column_stack([heldout[c] / ctx.sigma[c] for c in chans])
        G[~v] = 0.0
        Rn[~v] = 0.0
        num = np.convolve((G * Rn).sum(axis=1), np.ones(k), "same")
        den = np.convolve((G * G).sum(axis=1), np.ones(k), "same")
        s = np.where(den > 0, num / np.maximum(den, 1e-300), 0.0)
        se = 1.0 / np.sqrt(np.maximum(den, 1e-300))
        zs = s / se
        on = (zs > tr.threshold_z) & v
        wins = _windows(t, on, tr.min_length_s, tr.merge_s)
        if len(wins) < tr.min_windows:
            continue
        sizes, masks = [], []
        # the estimate is averaged over smooth_s and the residual over the derivative filter: the fault itself
        # is the window shrunk by half of each
        pad = 0.5 * tr.smooth_s
        wins = [(a + pad, b - pad) if b - a > 2 * pad else (0.5 * (a + b), 0.5 * (a + b)) for a, b in wins]
        for t0, t1 in wins:
            m = (t >= t0) & (t <= t1) & v
            g, r = G[m].ravel(), Rn[m].ravel()
            sizes.append(float(g @ r / max(g @ g, 1e-300)))
            masks.append(m)
        sizes = np.array(sizes)
        # held out: each window predicted with the mean size of the others
        pred = np.zeros_like(Rn)
        for j, m in enumerate(masks):
            others = np.delete(sizes, j).mean()
            pred[m] = others * G[m]
        sse_b = float((Rn[v] ** 2).sum())
        sse_a = float(((Rn - pred)[v] ** 2).sum())
        gain = sse_b - sse_a
        if best is None or gain > best["_gain"]:
            best = {"rotor": i + 1, "windows": [[float(a), float(b)] for a, b in wins], "sizes": sizes,
                    "_gain": gain, "_sse": (sse_b, sse_a), "_pred": pred, "_G": G, "_v": v}
    if best is None:
        return None
    sizes = best["sizes"]
    mean, spread = float(sizes.mean()), float(sizes.std(ddof=1)) if len(sizes) > 1 else 0.0
    sse_b, sse_a = best["_sse"]
    if (mean < tr.min_loss or spread > tr.max_size_spread * mean or sse_a > (1 - st.min_relative_gain) * sse_b):
        return None
    wins = best["windows"]
    length = float(np.mean([b - a for a, b in wins]))
    starts = np.array([a for a, _ in wins])
    every = float(np.median(np.diff(starts))) if len(starts) > 1 else float("nan")
    # per signal, before and after (held out), for the entry and its plot
    i = best["rotor"] - 1
    head = max(chans, key=lambda c: abs(lib.sensitivity.get((c, f"thrust_{i + 1}"), 0.0)) * ctx.sigma[c] ** -1)
    j = chans.index(head)
    vv = best["_v"]
    r_head = heldout[head][vv]
    after = r_head - best["_pred"][vv, j] * ctx.sigma[head]
    return {"kind": "transient", "signal": head, "rotor": best["rotor"], "windows": wins,
            "terms": [{"feature": f"thrust_{best['rotor']}", "coefficient": -mean,
                       "std": spread / np.sqrt(len(sizes))}],
            "loss": mean, "loss_std": spread, "length_s": length, "every_s": every, "count": len(wins),
            "physics": (f"rotor {best['rotor']} loses {100 * mean:.0f} ± {100 * spread:.0f} % of its thrust for "
                        f"{length:.2f} s, {len(wins)} times, every {every:.1f} s (an intermittent motor, ESC or "
                        "connector fault)"),
            "held_out": {"rmse_before": float(np.sqrt(np.mean(r_head ** 2))),
                         "rmse_after": float(np.sqrt(np.mean(after ** 2)))},
            "held_out_gain": 1.0 - sse_a / sse_b,
            "plot": plot_series(model.p_t[vv], r_head, after, st.plot_points),
            "_pred": {c: best["_pred"][:, jj] * ctx.sigma[c] for jj, c in enumerate(chans)}}


def plot_series(t: np.ndarray, before: np.ndarray, after: np.ndarray, points: int) -> dict:
    """A decimated before/after series for the report's plot (the held-out residual, the signal's unit)."""
    step = max(1, len(t) // points)
    # keep each stride's largest |before| so short windows (transients) stay visible
    idx = [a + int(np.argmax(np.abs(before[a:a + step]))) for a in range(0, len(t), step)]
    return {"t": t[idx], "before": before[idx], "after": after[idx]}


def _windows(t: np.ndarray, on: np.ndarray, min_len: float, merge: float) -> list[tuple[float, float]]:
    idx = np.flatnonzero(on)
    if not len(idx):
        return []
    runs, start, prev = [], idx[0], idx[0]
    for j in idx[1:]:
        if t[j] - t[prev] > merge:
            runs.append((t[start], t[prev]))
            start = j
        prev = j
    runs.append((t[start], t[prev]))
    return [(a, b) for a, b in runs if b - a >= min_len]


# ------------------------------------------------------------------------------------------ the stage
def _weak(vb, theta: np.ndarray, effect: str) -> bool:
    """The finding sits on a search bound or outside its plausible range."""
    for p, x in zip(vb[effect].params, theta[vb.slices[effect]]):
        lo, hi = p.plausible_range
        tol = 1e-3 * (p.hi - p.lo)
        if not lo <= x <= hi or x <= p.lo + tol or x >= p.hi - tol:
            return True
    return False


def _without(thetas: list[np.ndarray], vb, effects) -> list[np.ndarray]:
    out = []
    for th in thetas:
        th = th.copy()
        for e in effects:
            th[vb.slices[e]] = vb.nominal[vb.slices[e]]
        out.append(th)
    return out


def discover(ctx, names: list[str], final_cv, st: Discovery, tie_fraction: float) -> dict:
    """The discovery stage after the vocabulary's selection (module doc).

    names: the chosen effects in order; final_cv: their cross-validated result.  Returns
    {"discovered": [...], "unnamed": [...], "superseded": [{effect, reason}], "removed": [effect names]}.
    """
    vb = ctx.vocab
    thetas = list(final_cv.fold_thetas)
    D = Discoverer(ctx, st, final_cv.theta)
    allowed = {n for n in D.lib.names if any((rd := reading_of(n, c)) is not None and not rd.vocabulary
                                             for c in D.signals)}
    removed, superseded = [], []
    held_cur = final_cv.heldout
    # precedence, last finding first: does a term outside the vocabulary explain the finding's signals as well?
    for e in reversed(names):
        own = [c for c in vb[e].channels if c in D.signals]
        if not own:
            continue
        held_wo = ctx.heldout(_without(thetas, vb, removed + [e]))
        fits = D.run(held_wo, own, allowed)
        for c in list(fits):          # only plausible terms may take a finding's place: refit with those alone
            if not all(fits[c].plausible):
                keep = {f_ for f_, ok in zip(fits[c].features, fits[c].plausible) if ok}
                f2 = D.fit_signal(c, held_wo[c], keep) if keep else None
                if f2 is not None and all(f2.plausible):
                    fits[c] = f2
                else:
                    del fits[c]
        cur_blocks = {c: D._blocks(c, D._rows(c), held_cur[c][D._rows(c)]) for c in own}
        wo_blocks = {c: D._blocks(c, D._rows(c), held_wo[c][D._rows(c)]) for c in own}
        weak = _weak(vb, final_cv.theta, e)
        if not weak and _same_physics(e, fits):
            continue                  # the same force in other words: a plausible finding keeps its name
        wins, why = precedence_wins(fits, wo_blocks, cur_blocks, weak, st, tie_fraction)
        if wins:
            removed.append(e)
            held_cur = held_wo
            superseded.append({"effect": e, "parameters": vb.get(final_cv.theta, e),
                               "by": sorted({f_ for f in fits.values() for f_ in f.features}), "reason": why})
    theta = _without([final_cv.theta], vb, removed)[0]
    if removed:
        D = Discoverer(ctx, st, theta)
    out_entries = []
    # transients first (a fault left in the residual would leak into the term regression): the averaged constant
    # gain of the same rotor, if the vocabulary chose one, is the fault's average, not a finding of its own
    tr_removed = []
    if "motor_gain_mismatch" in names and "motor_gain_mismatch" not in removed:
        held_g = ctx.heldout(_without(thetas, vb, removed + ["motor_gain_mismatch"]))
        tr = transients(ctx, held_g, _without([theta], vb, ["motor_gain_mismatch"])[0], st)
        if tr is not None:
            d = vb.get(final_cv.theta, "motor_gain_mismatch")
            worst = int(np.argmax(np.abs(list(d.values())))) + 1
            if worst == tr["rotor"]:
                tr_removed = ["motor_gain_mismatch"]
                superseded.append({"effect": "motor_gain_mismatch", "parameters": d, "by": [f"transient rotor {worst}"],
                                   "reason": f"the constant gain of rotor {worst} is the average of its intermittent "
                                             "thrust loss"})
                held_cur = held_g
            else:
                tr = None
    else:
        tr = None
    if tr is None:
        tr = transients(ctx, held_cur, theta, st)
    removed += tr_removed
    resid = dict(held_cur)
    if tr is not None:
        for c, p in tr.pop("_pred").items():
            resid[c] = resid[c] - p
        out_entries.append(tr)
        # the closed loop's reaction to each fault lasts beyond it: those rows are no evidence of other physics
        t = ctx.model.p_t
        ex = np.zeros(len(t), bool)
        for a, b in tr["windows"]:
            ex |= (t >= a - st.transients.exclude_s) & (t <= b + st.transients.exclude_s)
        D.exclude = ex
    fits = D.run(resid)
    entries, unnamed = D.entries(fits)
    lags = [e for e in entries if e["kind"] == "sensor_lag" and e["lag_s"] > 0]
    if lags:
        # the sensors' low-pass models taken out, the terms are sought again without the lag operators
        for e in lags:
            for c, p in D.lowpass_prediction(e["sensor"], e["lag_s"]).items():
                if c in resid:
                    resid[c] = resid[c] - p
            v = D._rows(e["signal"])
            r = resid[e["signal"]][v]
            e["held_out"]["rmse_after"] = float(np.sqrt(np.mean(r * r)))
            e["plot"] = plot_series(ctx.model.p_t[v], held_cur[e["signal"]][v], r, st.plot_points)
        no_lag = {n for n in D.lib.names if "jerk" not in n}
        entries2, unnamed = D.entries(D.run(resid, allowed=no_lag))
        entries = [e for e in entries if e["kind"] == "sensor_lag"] + [e for e in entries2 if e["kind"] != "sensor_lag"]
    return {"discovered": out_entries + entries, "unnamed": unnamed, "superseded": superseded, "removed": removed,
            "vocabulary_like": D.vocabulary_like}


# ------------------------------------------------------------------------------------------ model it
def flyable_terms(entries: list[dict]) -> list[dict]:
    """The discovered terms the simulator can fly (sim/effects/discovered.py FORMS), as vehicle-file entries."""
    from sim.effects.discovered import form_of

    out = []
    for e in entries:
        if e["kind"] != "term":
            continue
        for t in e["terms"]:
            if form_of(e["signal"], t["feature"]) is not None:
                out.append({"signal": e["signal"], "feature": t["feature"], "coefficient": float(t["coefficient"]),
                            "std": float(t["std"]), "physics": e["physics"]})
    return out


def with_terms(cfg, terms: list[dict], source: str = "discovered"):
    """cfg with the vehicle's discovered terms extended by `terms` (flown by sim.dynamics)."""
    from sim.config import apply_overrides

    old = [t.model_dump() for t in cfg.vehicle.discovered]
    return apply_overrides(cfg, {"vehicle": {"discovered": old + terms}}, source)


def outside_features(lib: Library, signals, without=()) -> set[str]:
    """The library's features whose reading (on some signal) is no vocabulary effect's, without the lag operators
    and the feature families `without`."""
    return {n for n in lib.names if "jerk" not in n and any(
        (rd := reading_of(n, c)) is not None and not rd.vocabulary and family(n, c)[0] not in without
        for c in signals)}


def calibration_discovery(ctxs: list, theta: np.ndarray, st: Discovery, outside_only: bool = False,
                          without=()) -> dict:
    """Discovery on each calibration flight's residual at the calibrated parameters; a term found on at least
    half of the flights (same signal and feature) goes into the vehicle file with the flights' mean coefficient,
    a sensor lag found so into the sensors file (`qball calibrate`).  outside_only: only features no vocabulary
    effect reads, less the families `without`."""
    per_flight, found, lags = [], {}, {"gyro": [], "accel": []}
    for ctx in ctxs:
        held = ctx.heldout([theta] * len(ctx.cv.train))
        D = Discoverer(ctx, st, theta)
        entries, unnamed = D.entries(D.run(held, allowed=outside_features(D.lib, D.signals, without) if outside_only else None))
        per_flight.append([{k: v for k, v in e.items() if k != "plot"} for e in entries])
        for t in flyable_terms(entries):
            found.setdefault((t["signal"], t["feature"]), []).append(t)
        for e in entries:
            if e["kind"] == "sensor_lag":
                lags[e["sensor"]].append(e["lag_s"])
    need = max(1, int(np.ceil(0.5 * len(ctxs))))
    terms = []
    for (sig, feat), ts in found.items():
        if len(ts) >= need:
            c = np.array([t["coefficient"] for t in ts])
            terms.append({"signal": sig, "feature": feat, "coefficient": float(c.mean()),
                          "std": float(c.std(ddof=1)) if len(c) > 1 else ts[0]["std"], "physics": ts[0]["physics"]})
    lag = {s: float(np.mean(v)) for s, v in lags.items() if len(v) >= need and np.mean(v) > 0}
    return {"terms": terms, "lowpass_s": lag, "per_flight": per_flight}


def merge_discoveries(first: dict, second: dict) -> dict:
    """Terms found before the vocabulary's fit (flown in it) and after it: one list, same forms summed."""
    out = {}
    for t in first.get("terms", []) + second.get("terms", []):
        key = (t["signal"], t["feature"])
        if key in out:
            out[key] = {**out[key], "coefficient": out[key]["coefficient"] + t["coefficient"],
                        "std": float(np.hypot(out[key]["std"], t["std"]))}
        else:
            out[key] = dict(t)
    return {"terms": list(out.values()), "lowpass_s": second.get("lowpass_s", {}),
            "per_flight": first.get("per_flight", []) + second.get("per_flight", []),
            "before_fit": first.get("terms", []), "after_fit": second.get("terms", [])}
