"""Analytic path of two Qballs exchanging places around a spherical obstacle (thesis Fig. 39).

Independent of the IDVD planner (sim/planning): a closed-form, smooth path good
enough to ask "what DOP does a vehicle see along such a flight".

Qball A flies from S_A to S_B while Qball B flies from S_B to S_A, both in time
T.  With tau = t / T, the progress s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5
(minimum jerk: s, s', s'' = 0, 0, 0 at the start and 1, 0, 0 at the end), and
for each vehicle, with its own horizontal chord c = end - start and the unit
horizontal normal n = z x c / |c| ("keep to the left", so A and B pass on
opposite sides):

    horizontal(s) = start_h + c g(s) + w n sin^2(pi s),   g(s) = 3 s^2 - 2 s^3
    z(s)          = z0 + (z1 - z0) g(s) + (z_peak - (z0 + z1)/2) sin(pi s)

so both take off and land vertically (horizontal terms have zero slope in s at
the ends), meet their highest point z_peak at mid-path, beside and above the
obstacle, and are at rest with zero acceleration at both ends.  Units: metres,
seconds, frame W (x North, y West, z Up).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.dop.config import ExchangeConfig


@dataclass(frozen=True)
class ExchangePaths:
    """t (M,) s; a, b (M,3) positions of Qball A and Qball B in W, m."""

    t: np.ndarray
    a: np.ndarray
    b: np.ndarray


def min_jerk(tau: np.ndarray) -> np.ndarray:
    """Progress 0 -> 1 with zero velocity and acceleration at both ends."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)


def single_path(start, end, s: np.ndarray, peak_height: float, lateral_offset: float) -> np.ndarray:
    """Positions (M,3) at progress s (M,) from start to end (both (3,), W, m); see the module docstring."""
    start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    chord = end[:2] - start[:2]
    length = float(np.hypot(*chord))
    if length == 0:
        raise ValueError("start and end must differ horizontally")
    normal = np.array([-chord[1], chord[0]]) / length  # z x c: to the left of the direction of travel
    g = 3.0 * s**2 - 2.0 * s**3
    bulge = np.sin(np.pi * s)
    horiz = start[:2] + np.outer(g, chord) + lateral_offset * np.outer(bulge**2, normal)
    mid_z = 0.5 * (start[2] + end[2])
    z = start[2] + (end[2] - start[2]) * g + (peak_height - mid_z) * bulge
    return np.column_stack([horiz, z])


def clearances(paths: ExchangePaths, cfg: ExchangeConfig) -> dict:
    """Smallest surface gaps, m: vehicle to obstacle (minus both radii) and vehicle to vehicle (minus two radii)."""
    c = np.asarray(cfg.obstacle_centre_m)
    d_obs = min(np.linalg.norm(paths.a - c, axis=1).min(), np.linalg.norm(paths.b - c, axis=1).min())
    d_ab = np.linalg.norm(paths.a - paths.b, axis=1).min()
    return {
        "obstacle_gap_m": float(d_obs - cfg.obstacle_radius_m - cfg.vehicle_radius_m),
        "vehicle_gap_m": float(d_ab - 2.0 * cfg.vehicle_radius_m),
    }


def exchange_paths(cfg: ExchangeConfig) -> ExchangePaths:
    """Sample both paths at cfg.rate_hz over cfg.duration_s; raises ValueError if they would collide."""
    n = int(round(cfg.duration_s * cfg.rate_hz)) + 1
    t = np.linspace(0.0, cfg.duration_s, n)
    s = min_jerk(t / cfg.duration_s)
    a = single_path(cfg.start_a_m, cfg.start_b_m, s, cfg.peak_height_m, cfg.lateral_offset_m)
    b = single_path(cfg.start_b_m, cfg.start_a_m, s, cfg.peak_height_m, cfg.lateral_offset_m)
    paths = ExchangePaths(t, a, b)
    gaps = clearances(paths, cfg)
    bad = {k: v for k, v in gaps.items() if v < 0}
    if bad:
        raise ValueError(f"exchange scenario collides: {bad}; move the starts or raise lateral_offset_m / peak_height_m")
    return paths
