"""Closed-loop step and frequency response of each axis, estimated from any recording's set point and measured motion.

What PX4's flight review (PID-Analyzer) and ArduPilot's PID review show, on this
project's recording columns (recording.md; measured columns only, never `true_`):
over the airborne rows, resampled to a uniform rate, the set point x and the
measured motion y of an axis give the averaged spectra of Hann-windowed,
half-overlapping segments (scipy.signal.csd, welch, coherence: Welch's method);
the closed loop's frequency response is H = Pxy / Pxx (on the signals' increments, so a
set-point step is an impulse with a flat spectrum), and its step response the
running sum of the impulse response h, the deconvolution of the increments by ridge least
squares over the whole airborne record (dy = h * dx; reg keeps what the flight never
excited from being divided by almost nothing).  An axis whose set point barely moves (its excitation below
`min_setpoint_std`) is left out with the reason.

Settings: configs/tuning/step_response.yaml (StepResponseSettings).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from pydantic import Field

from sim.config import CONFIG_DIR, _Strict, load


class AxisSettings(_Strict):
    setpoint: str
    measured: list[str] = Field(min_length=1, description="the first of these the recording has is used")
    window_s: float = Field(gt=0, le=600, description="segment length of the spectral estimate, s")
    horizon_s: float = Field(gt=0, le=600, description="length of the step response shown, s")
    min_setpoint_std: float = Field(gt=0, description="the set point's standard deviation must reach this (its unit)")
    loop: str = Field(description="the linearized loop (sim/control/stability.py) whose predicted step it is compared with")


class StepResponseSettings(_Strict):
    rate_hz: float = Field(gt=0, le=1000, description="uniform resampling rate, Hz")
    regularization: float = Field(gt=0, lt=1, description="ridge term of the deconvolution, a fraction of the "
                                  "set-point increments' energy")
    axes: dict[str, AxisSettings]


def load_step_settings(path: str | Path | None = None) -> StepResponseSettings:
    return load(StepResponseSettings, path or CONFIG_DIR / "tuning" / "step_response.yaml")


AIRBORNE_STATES = (1, 4)     # take-off .. continuous hover of the waypoint state machine (sim/guidance/waypoints.py)


def airborne(rec) -> np.ndarray:
    """Rows from the take-off to the landing (all rows of a recording without the state machine's column)."""
    if "fsm_state" not in rec:
        return np.ones(len(rec), bool)
    s = np.asarray(rec["fsm_state"])
    return (s >= AIRBORNE_STATES[0]) & (s <= AIRBORNE_STATES[1])


def estimate_axis(t: np.ndarray, x: np.ndarray, y: np.ndarray, a: AxisSettings, st: StepResponseSettings) -> dict:
    """{t, step, freq_hz, gain, phase_deg, coherence, explained} of set point x -> measured y, or {"why": ...}.

    explained: the fraction of the measured motion's variance the estimated response reproduces from the
    set point (low: the motion is mostly something else, e.g. ground contact, noise, a limit cycle).
    """
    from scipy import signal

    ok = np.isfinite(t) & np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 10:
        return {"why": "too few airborne samples with both the set point and the measurement"}
    t, x, y = t[ok], x[ok], y[ok]
    dt = 1.0 / st.rate_hz
    tu = np.arange(t[0], t[-1], dt)
    xu, yu = np.interp(tu, t, x), np.interp(tu, t, y)
    if np.std(xu) < a.min_setpoint_std:
        return {"why": f"the set point barely moves (std {np.std(xu):.3g} < {a.min_setpoint_std:g}): "
                       "nothing to estimate a response from"}
    n = int(round(a.window_s / dt))
    if len(tu) < n:
        return {"why": f"the airborne part ({tu[-1] - tu[0]:.1f} s) is shorter than one {a.window_s:g} s window"}
    # on the increments: the same H (Y / X = sY / sX), but a set-point step is an impulse there, whose flat
    # spectrum the deconvolution divides by without losing the low frequencies (the step's final value)
    dx, dy = np.diff(xu), np.diff(yu)
    f, pxx = signal.welch(dx, fs=st.rate_hz, nperseg=n, detrend="constant")
    _, pxy = signal.csd(dx, dy, fs=st.rate_hz, nperseg=n, detrend="constant")
    _, coh = signal.coherence(dx, dy, fs=st.rate_hz, nperseg=n, detrend="constant")
    m = int(round(a.horizon_s / dt))
    h = fir_deconvolution(dx, dy, m, st.regularization)
    step = np.cumsum(h)
    y_fit = yu[0] + np.concatenate([[0.0], np.cumsum(np.convolve(dx, h)[:len(dy)])])
    explained = float(1.0 - np.var(yu - y_fit) / max(np.var(yu), 1e-30))
    H = pxy / np.where(pxx > 0, pxx, np.inf)
    keep = f > 0
    return {"t": (np.arange(m) * dt).tolist(), "step": step.tolist(), "freq_hz": f[keep].tolist(),
            "gain": np.abs(H[keep]).tolist(), "phase_deg": np.degrees(np.angle(H[keep])).tolist(),
            "coherence": coh[keep].tolist(), "samples": int(len(tu)), "explained": explained}


def fir_deconvolution(dx: np.ndarray, dy: np.ndarray, m: int, reg: float) -> np.ndarray:
    """The m-tap impulse response h with dy = h * dx: ridge least squares over the whole record.

    (X'X + reg tr(X'X) / m I) h = X'dy, X the Toeplitz matrix of dx; X'X from the input's autocorrelation
    (scipy.linalg.toeplitz), so the cost is O(N m + m^3) whatever the flight's length.
    """
    from scipy.linalg import solve, toeplitz

    n = len(dx)
    r = np.correlate(dx, dx, "full")[n - 1:n - 1 + m]               # autocorrelation, lags 0..m-1
    c = np.correlate(dy, dx, "full")[n - 1:n - 1 + m]               # cross-correlation: sum_k dy[k] dx[k - j]
    R = toeplitz(r)
    R[np.diag_indices(m)] += reg * r[0]
    return solve(R, c, assume_a="pos")


def step_responses(rec, st: StepResponseSettings | None = None) -> dict[str, dict]:
    """Axis -> its estimate (estimate_axis) or {"why": ...}, from one recording's measured columns."""
    st = st or load_step_settings()
    rec = rec.without_truth() if hasattr(rec, "without_truth") else rec
    air = airborne(rec)
    out = {}
    for name, a in st.axes.items():
        meas = next((c for c in a.measured if c in rec), None)
        if a.setpoint not in rec or meas is None:
            out[name] = {"why": f"the recording has no {a.setpoint} or {' / '.join(a.measured)} column"}
            continue
        if air.sum() < 10:
            out[name] = {"why": "the recording has no airborne part"}
            continue
        r = estimate_axis(np.asarray(rec["t"], float)[air], np.asarray(rec[a.setpoint], float)[air],
                          np.asarray(rec[meas], float)[air], a, st)
        out[name] = {"setpoint": a.setpoint, "measured": meas, "loop": a.loop, **r}
    return out


def predicted_steps(gains, vehicle, plant, st: StepResponseSettings | None = None) -> dict[str, dict]:
    """Axis -> {t, step} of the design's linearized closed loop (sim/control/stability.py) for that axis."""
    from sim.control.stability import flight_loops, step_figures

    st = st or load_step_settings()
    loops = {lp.name: lp for lp in flight_loops(gains, vehicle, plant)}
    out = {}
    for name, a in st.axes.items():
        lp = next((lp for n, lp in loops.items() if n.startswith(a.loop)), None)
        fig = step_figures(lp) if lp is not None else None
        if fig and not fig.get("stable", True):
            out[name] = {"unstable": True, "loop": lp.name}
        elif fig and fig.get("t") is not None:
            tt = np.asarray(fig["t"])
            keep = tt <= a.horizon_s
            out[name] = {"t": tt[keep][::10].tolist(), "step": np.asarray(fig["y"])[keep][::10].tolist(),
                         "loop": lp.name}
    return out


def step_figure(flown: dict, predicted: dict[str, dict], out: str | Path, title: str = "") -> Path:
    """One panel per axis: the step response estimated from the flight against each prediction ({label: steps})."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes = [k for k in flown if "step" in flown[k]] or list(flown)[:1]
    fig, axs = plt.subplots(1, len(axes), figsize=(4.2 * len(axes), 3.4), squeeze=False)
    for ax, name in zip(axs[0], axes):
        e = flown[name]
        if "step" in e:
            ax.plot(e["t"], e["step"], "k", lw=2, label="flown (estimated)")
        else:
            ax.text(0.5, 0.5, e.get("why", "")[:60], ha="center", va="center", wrap=True, fontsize=7,
                    transform=ax.transAxes)
        notes = []
        for (label, pred), style in zip(predicted.items(), ("C0--", "C1-", "C2:")):
            if name in pred and pred[name].get("unstable"):
                notes.append(f"{label}: unstable (linearized)")
            elif name in pred:
                ax.plot(pred[name]["t"], pred[name]["step"], style, label=label)
        for i, note in enumerate(notes):
            ax.text(0.98, 0.04 + 0.08 * i, note, ha="right", fontsize=7, color="C3", transform=ax.transAxes)
        ax.axhline(1.0, color="0.7", lw=0.8)
        ex = e.get("explained")
        ax.set_title(name + (f" (set point explains {100 * ex:.0f} % of the motion)" if ex is not None else ""),
                     fontsize=9)
        ax.set_xlabel("time after the step, s")
        ax.grid(alpha=0.3)
    axs[0][0].set_ylabel("response to a unit set-point step")
    axs[0][0].legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
