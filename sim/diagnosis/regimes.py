"""Flight-regime variables on the log grid: where a residual lives (height, speed, throttle, battery, attitude).

All from measured signals: height above the floor from the motion capture
(corrected by the fitted height scale when there is one, else the sonar),
horizontal speed and climb rate from the motion-capture velocity, throttle as
the mean PWM duty, battery voltage, tilt from the motion-capture attitude.
"""
from __future__ import annotations

import numpy as np

from sim.diagnosis.signals import Signals

# name -> (unit, format, phrase, least 10-90 % spread over the flight for the variable to describe a regime)
REGIMES = {
    "height": ("m", "{:.2f}", "height", 0.1),
    "speed": ("m/s", "{:.2f}", "horizontal speed", 0.1),
    "climb_rate": ("m/s", "{:.2f}", "vertical speed", 0.1),
    "throttle": ("duty", "{:.4f}", "mean PWM duty", 0.002),
    "battery": ("V", "{:.2f}", "battery voltage", 0.2),
    "tilt": ("deg", "{:.1f}", "tilt", 1.0),
    "rotation_rate": ("deg/s", "{:.0f}", "rotation rate", 5.0),
}


def regime_variables(sig: Signals, delay_s: float, scale: float = 1.0, offset: float = 0.0) -> dict[str, np.ndarray]:
    """Each regime variable at the grid times (NaN where unknown)."""
    n = len(sig.t)
    out = {k: np.full(n, np.nan) for k in REGIMES}
    out["throttle"] = sig.pwm.mean(axis=1)
    if sig.gyro is not None:
        out["rotation_rate"] = np.degrees(np.linalg.norm(sig.gyro, axis=1))
    if sig.battery is not None:
        out["battery"] = sig.battery
    m = sig.mocap
    if m is not None:
        (pos, vel, ang), ok = m.at(sig.t, delay_s, [m.pos, m.vel, m.ang])
        floor = sig.floor_level if sig.floor_level is not None else offset
        out["height"] = np.where(ok, (pos[:, 2] - floor) / scale, np.nan)
        out["speed"] = np.where(ok, np.hypot(vel[:, 0], vel[:, 1]), np.nan)
        out["climb_rate"] = np.where(ok, vel[:, 2] / scale, np.nan)
        out["tilt"] = np.where(ok, np.degrees(np.arccos(np.clip(np.cos(ang[:, 0]) * np.cos(ang[:, 1]), -1, 1))), np.nan)
    elif sig.sonar is not None:
        out["height"] = sig.sonar
    return out


def at_times(var: np.ndarray, grid_t: np.ndarray, tq: np.ndarray) -> np.ndarray:
    k = np.clip(np.searchsorted(grid_t, tq), 0, len(grid_t) - 1)
    return var[k]
