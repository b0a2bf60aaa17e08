"""The thesis' Optitrack height mapping factor (gnc.md flight test 2, eq. 46-47), and what supersedes it.

The thesis averaged the steady-state sonar and Optitrack heights per height
band [0, 0.5), [0.5, 1.0), ... m and corrected the Optitrack height by
K_map(band) = mean(sonar) / mean(optitrack).  This is reproduced here two ways:
by the project's own implementation (`sim.analysis.step_metrics.height_mapping_factors`,
which needs the height command) and, for any recording, on steady rows
(|climb rate| < STEADY_CLIMB_M_S) grouped by sonar height.  A fitted
`mocap_height_scale` (mocap_z = scale z + offset) predicts every band's factor
with two numbers: K(h) = h / (scale h + offset).
"""
from __future__ import annotations

import math

import numpy as np

from sim.diagnosis.signals import Signals
from sim.recording import Recording

BAND_M = 0.5
STEADY_CLIMB_M_S = 0.05
MIN_ROWS = 100


def band_factors(sig: Signals, delay_s: float) -> list[dict]:
    """K_map per sonar-height band from steady rows (no height command needed)."""
    if sig.mocap is None or sig.sonar is None:
        return []
    m = sig.mocap
    (pos, vel), ok = m.at(sig.t, delay_s, [m.pos, m.vel])
    son = sig.sonar
    steady = ok & np.isfinite(son) & (np.abs(vel[:, 2]) < STEADY_CLIMB_M_S) & ~sig.on_floor
    out = []
    if not steady.any():
        return out
    bands = np.floor(son[steady] / BAND_M + 1e-9).astype(int)
    for b in np.unique(bands):
        sel = np.flatnonzero(steady)[bands == b]
        if len(sel) < MIN_ROWS:
            continue
        ms, mo = float(np.mean(son[sel])), float(np.mean(pos[sel, 2]))
        out.append({"band_m": [b * BAND_M, (b + 1) * BAND_M], "rows": int(len(sel)), "sonar_mean_m": ms,
                    "optitrack_mean_m": mo, "height_error_m": mo - ms, "k_map": ms / mo if mo else math.nan})
    return out


def thesis_mapping(rec: Recording) -> list[dict]:
    """The project's eq. 46-47 implementation when the recording has the height command; else []."""
    if not all(c in rec for c in ("cmd_z", "sonar", "mocap_z")):
        return []
    from sim.analysis.step_metrics import height_mapping_factors
    try:
        return height_mapping_factors(rec)
    except (ValueError, IndexError, KeyError):
        return []


def predicted_factor(h: float, scale: float, offset: float) -> float:
    den = scale * h + offset
    return h / den if den else math.nan


def height_mapping(rec: Recording, sig: Signals, delay_s: float, fitted: dict | None) -> dict:
    """The JSON block: the thesis' per-band factors and, when fitted, the scale/offset model's factors."""
    bands = band_factors(sig, delay_s)
    thesis = thesis_mapping(rec)
    out = {"method": "K_map = mean(sonar) / mean(optitrack) per 0.5 m height band (thesis eq. 46-47)",
           "bands": bands, "by_height_command": thesis}
    if fitted:
        s, o = fitted["scale"], fitted["offset_m"]
        for b in bands:
            b["k_fit"] = predicted_factor(b["sonar_mean_m"], s, o)
        for b in thesis:
            b["k_fit"] = predicted_factor(b["sonar_mean_m"], s, o)
        out["superseded_by"] = {"effect": "mocap_height_scale", "scale": s, "offset_m": o,
                                "note": "one line mocap_z = scale z + offset replaces the table of per-band factors"}
    return out
