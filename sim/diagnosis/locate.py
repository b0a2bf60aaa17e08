"""Locate the nominal model's mismatches: which signal, which time windows, which flight regime.

A mismatch is a stretch of at least `min_length_s` where the rolling RMS of a
channel's nominal residual (over `window_s`) exceeds `threshold` times the
channel's noise level; stretches closer than `merge_s` are one mismatch.  Its
regime is the flight-regime variable (regimes.py) whose values inside the
window differ most from the rest of the airborne flight, stated as
"below 0.3 m height" or "above 0.45 m/s horizontal speed"; a window covering
most of the flight with no distinct regime is "throughout the flight".
"""
from __future__ import annotations

import numpy as np

from sim.diagnosis.effects import CHANNEL_INFO
from sim.diagnosis.regimes import REGIMES, at_times
from sim.diagnosis.settings import Locate

SEPARATION_MIN = 0.4      # |residual-weighted median inside - flight median| / flight's 10-90 % spread
THROUGHOUT_FRACTION = 0.6


def rolling_rms(t: np.ndarray, r: np.ndarray, window_s: float) -> np.ndarray:
    c = np.concatenate([[0.0], np.cumsum(r * r)])
    lo = np.searchsorted(t, t - 0.5 * window_s)
    hi = np.searchsorted(t, t + 0.5 * window_s, side="right")
    return np.sqrt((c[hi] - c[lo]) / np.maximum(hi - lo, 1))


def _runs(t: np.ndarray, above: np.ndarray, merge_s: float) -> list[tuple[int, int]]:
    idx = np.flatnonzero(above)
    if not len(idx):
        return []
    runs, start = [], idx[0]
    for a, b in zip(idx[:-1], idx[1:]):
        if t[b] - t[a] > merge_s:
            runs.append((start, a))
            start = b
    runs.append((start, idx[-1]))
    return runs


def _wquantile(x: np.ndarray, w: np.ndarray, q: float) -> float:
    o = np.argsort(x)
    c = np.cumsum(w[o])
    return float(x[o][min(np.searchsorted(c, q * c[-1]), len(x) - 1)])


def describe_regime(inside: dict[str, np.ndarray], weight: np.ndarray, flight: dict[str, np.ndarray],
                    frac_of_flight: float) -> str:
    """The regime where the residual energy (weight = r^2) of a window lies, against the whole flight."""
    best, best_sep, best_x, best_w = None, SEPARATION_MIN, None, None
    for k, x in inside.items():
        ok = np.isfinite(x)
        f = flight[k][np.isfinite(flight[k])]
        if ok.sum() < 5 or len(f) < 20 or weight[ok].sum() <= 0:
            continue
        q10, q90 = np.percentile(f, [10, 90])
        if q90 - q10 < REGIMES[k][3]:
            continue      # the flight hardly varies in it (the battery over a short flight): no regime
        spread = q90 - q10
        sep = abs(_wquantile(x[ok], weight[ok], 0.5) - np.median(f)) / spread
        if sep > best_sep:
            best, best_sep, best_x, best_w = k, sep, x[ok], weight[ok]
    if best is None:
        return "throughout the flight" if frac_of_flight >= THROUGHOUT_FRACTION else "no distinct regime"
    f = flight[best][np.isfinite(flight[best])]
    unit, fmt, phrase, _ = REGIMES[best]
    unit = "" if unit == "duty" else f" {unit}"
    if _wquantile(best_x, best_w, 0.5) < np.median(f):
        return f"below {fmt.format(_wquantile(best_x, best_w, 0.8))}{unit} {phrase}"
    return f"above {fmt.format(_wquantile(best_x, best_w, 0.2))}{unit} {phrase}"


def find_mismatches(times: dict, valid: dict, res: dict, weight: dict, sigma: dict, regime_vars: dict,
                    grid_t: np.ndarray, airborne_t: np.ndarray, cfg: Locate) -> list[dict]:
    """Mismatch windows of every channel, strongest first (see module doc); weight: relative noise weights."""
    flight = {k: at_times(v, grid_t, airborne_t) for k, v in regime_vars.items()}
    total = max(float(airborne_t[-1] - airborne_t[0]), 1e-9) if len(airborne_t) else 1e-9
    out = []
    for c, r in res.items():
        v = valid[c]
        t, x = times[c][v], r[v]
        if len(t) < 20:
            continue
        z = rolling_rms(t, x * weight[c][v], cfg.window_s) / sigma[c]
        found = []
        for a, b in _runs(t, z > cfg.threshold, cfg.merge_s):
            t0, t1 = t[a] - 0.5 * cfg.window_s, t[b] + 0.5 * cfg.window_s
            if t1 - t0 < cfg.min_length_s:
                continue
            sel = (t >= t0) & (t <= t1)
            rms = float(np.sqrt(np.mean(x[sel] ** 2)))
            inside = {k: at_times(vv, grid_t, t[sel]) for k, vv in regime_vars.items()}
            covered = float(sel.sum()) / len(t) * (t[-1] - t[0]) / total
            found.append({"signal": c, "t_start": round(float(t0), 2), "t_end": round(float(t1), 2),
                          "rmse": rms, "noise_rmse": sigma[c], "unit": CHANNEL_INFO[c][1],
                          "regime": describe_regime(inside, x[sel] ** 2, flight, covered),
                          "description": CHANNEL_INFO[c][0],
                          "_score": (rms / sigma[c]) ** 2 * (t1 - t0)})
        found.sort(key=lambda m: -m["_score"])
        out += found[:cfg.max_per_signal]
    out.sort(key=lambda m: -m["_score"])
    for m in out:
        m.pop("_score")
    return out
