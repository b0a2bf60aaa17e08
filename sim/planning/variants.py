"""A seeded family of variants of the thesis' mission, for the benchmark and the tests.

Each variant moves and resizes the obstacle, changes the desired arrival time,
and moves the start and the goal; everything else (limits, bounds, planner
settings) is the thesis mission's.  Same seed, same family.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.config import load_sim_config, validate

from .problem import IdvdMission, load_mission

THESIS_MISSION = "idvd_obstacle"


@dataclass(frozen=True)
class VariantRanges:
    """Uniform ranges of the variations (m, s); positions relative to the thesis' (-1.5, 0, 1) -> (1.5, 0, 1)."""

    obstacle_dx_m: tuple[float, float] = (-0.5, 0.5)
    obstacle_dy_m: tuple[float, float] = (-0.4, 0.4)
    obstacle_radius_m: tuple[float, float] = (0.25, 0.55)
    desired_time_s: tuple[float, float] = (12.0, 40.0)
    endpoint_dxy_m: tuple[float, float] = (-0.3, 0.3)
    endpoint_dz_m: tuple[float, float] = (-0.2, 0.2)


def thesis_mission() -> IdvdMission:
    return load_mission(THESIS_MISSION)


#: draws per variant before giving up on one whose start and goal clear the safe zone
MAX_DRAWS = 100


def variant(base: IdvdMission, rng: np.random.Generator, vehicle_radius_m: float,
            ranges: VariantRanges = VariantRanges()) -> IdvdMission:
    """One random variant of `base` (a single-vehicle mission with one cylinder), well posed.

    Draws again (same generator, so still deterministic) while the start or the goal
    lies inside the obstacle's safe zone: such a problem has no solution at all.
    """
    for _ in range(MAX_DRAWS):
        m = _draw(base, rng, ranges)
        ob = m.obstacles[0]
        safe = ob.radius_m + (m.vehicle_radius_m or vehicle_radius_m) + m.clearance_margin_m
        ends = [m.vehicles[0].start.position_m, m.vehicles[0].goal.position_m]
        if all(np.hypot(p[0] - ob.center_m[0], p[1] - ob.center_m[1]) > safe for p in ends):
            return m
    raise RuntimeError("could not draw a well-posed variant; the ranges are too wide")


def _draw(base: IdvdMission, rng: np.random.Generator, ranges: VariantRanges) -> IdvdMission:
    d = base.model_dump()
    ob = dict(d["obstacles"][0])
    cx, cy = ob["center_m"][:2]
    ob["center_m"] = [cx + rng.uniform(*ranges.obstacle_dx_m), cy + rng.uniform(*ranges.obstacle_dy_m)]
    ob["radius_m"] = rng.uniform(*ranges.obstacle_radius_m)
    d["obstacles"] = [ob]
    d["desired_time_s"] = rng.uniform(*ranges.desired_time_s)
    v = d["vehicles"][0]
    for end in ("start", "goal"):
        p = np.array(v[end]["position_m"], dtype=float)
        p[:2] += rng.uniform(*ranges.endpoint_dxy_m, size=2)
        p[2] += rng.uniform(*ranges.endpoint_dz_m)
        v[end]["position_m"] = p.tolist()
    d["name"] = f"{base.name}_variant"
    return validate(IdvdMission, _plain(d), "<variant>")


def _plain(obj):
    """model_dump gives tuples and numpy floats; make plain lists/floats for re-validation."""
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.floating):
        return float(obj)
    return obj


def family(n: int = 100, seed: int = 2013, base: IdvdMission | None = None,
           ranges: VariantRanges = VariantRanges(), vehicle_radius_m: float | None = None) -> list[IdvdMission]:
    """n seeded, well-posed variants of the thesis mission (or of `base`).

    vehicle_radius_m: for posing the variants when the mission does not give one
    (default: the default sim config's vehicle).
    """
    base = base or thesis_mission()
    if vehicle_radius_m is None:
        vehicle_radius_m = load_sim_config().vehicle.radius_m
    rng = np.random.default_rng(seed)
    return [variant(base, rng, vehicle_radius_m, ranges) for _ in range(n)]
