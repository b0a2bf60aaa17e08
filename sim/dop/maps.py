"""DOP over horizontal grids and along trajectories, and their summary statistics.

All coordinates in W (x North, y West, z Up), metres.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.dop.cameras import CameraArray
from sim.dop.config import RoomConfig, ZoneConfig
from sim.dop.dop import DEFAULT_RCOND, DopResult, evaluate


@dataclass(frozen=True)
class DopMap:
    """A DOP map at one height: grid axes x (nx,), y (ny,), results shaped (ny, nx)."""

    height_m: float
    x: np.ndarray
    y: np.ndarray
    result: DopResult


def grid_points(x: np.ndarray, y: np.ndarray, z: float) -> np.ndarray:
    """(ny*nx, 3) points of the horizontal grid x by y at height z (row-major over y, then x)."""
    gx, gy = np.meshgrid(x, y)
    return np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, float(z))])


def axis(lo: float, hi: float, spacing: float) -> np.ndarray:
    """Samples from lo to hi inclusive, at most ``spacing`` apart."""
    n = max(2, int(np.ceil((hi - lo) / spacing - 1e-9)) + 1)
    return np.linspace(lo, hi, n)


def dop_map(cams: CameraArray, x: np.ndarray, y: np.ndarray, z: float, model: str = "pseudorange",
            ideal: bool = False, min_cameras: int | None = None, rcond: float = DEFAULT_RCOND) -> DopMap:
    res = evaluate(grid_points(x, y, z), cams, model, ideal, min_cameras, rcond)
    return DopMap(float(z), x, y, res.reshape((len(y), len(x))))


def room_map(cams: CameraArray, room: RoomConfig, n: int, z: float, **kw) -> DopMap:
    """A map over the whole room floor plan, n x n points."""
    return dop_map(cams, np.linspace(*room.x_m, n), np.linspace(*room.y_m, n), z, **kw)


def zone_map(cams: CameraArray, zone: ZoneConfig, spacing: float, z: float, **kw) -> DopMap:
    """A map over the flyable zone, samples at most ``spacing`` apart (for statistics)."""
    return dop_map(cams, axis(*zone.x_m, spacing), axis(*zone.y_m, spacing), z, **kw)


def _num(v) -> float | None:
    """JSON-safe float: NaN/inf (no tracked point) become None."""
    v = float(v)
    return v if np.isfinite(v) else None


def summarize(res: DopResult) -> dict:
    """Statistics of a result over its points: tracked fraction, medians and maxima over tracked points."""
    t = res.tracked.ravel()
    out = {
        "points": int(t.size),
        "tracked_fraction": float(t.mean()) if t.size else 0.0,
        "seen_ge3_fraction": float((res.count.ravel() >= 3).mean()) if t.size else 0.0,
        "visible_cameras_mean": float(res.count.mean()) if t.size else 0.0,
        "visible_cameras_min": int(res.count.min()) if t.size else 0,
        "visible_cameras_max": int(res.count.max()) if t.size else 0,
    }
    for k in ("gdop", "pdop", "hdop", "vdop"):
        v = getattr(res, k).ravel()[t]
        out[f"{k}_median"] = _num(np.median(v)) if v.size else None
        out[f"{k}_max"] = _num(v.max()) if v.size else None
    r = res.ratio.ravel()[t]
    out["vdop_hdop_ratio_median"] = _num(np.median(r)) if r.size else None
    out["vdop_hdop_ratio_min"] = _num(r.min()) if r.size else None
    out["vdop_hdop_ratio_max"] = _num(r.max()) if r.size else None
    return out


@dataclass(frozen=True)
class TrajectoryDop:
    """DOP along a path: t (M,) s (or sample index), points (M,3) in W, result (M,)."""

    t: np.ndarray
    points: np.ndarray
    result: DopResult

    def summary(self) -> dict:
        s = summarize(self.result)
        s["height_min_m"] = float(self.points[:, 2].min())
        s["height_max_m"] = float(self.points[:, 2].max())
        return s


def trajectory_dop(points, cams: CameraArray, t=None, model: str = "pseudorange", ideal: bool = False,
                   min_cameras: int | None = None, rcond: float = DEFAULT_RCOND) -> TrajectoryDop:
    """DOP at each sample of a path (points (M,3) in W, m); VDOP/HDOP is ``result.ratio``."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    t = np.arange(len(pts), dtype=float) if t is None else np.asarray(t, dtype=float)
    return TrajectoryDop(t, pts, evaluate(pts, cams, model, ideal, min_cameras, rcond))
