"""DOP maps of the motion-capture cameras (thesis chapter V) for the console and the 3D view."""
from __future__ import annotations

from functools import lru_cache
from typing import Literal

import numpy as np
from fastapi import APIRouter, Query

from sim.dop.cameras import CameraArray
from sim.dop.config import load_camera_file
from sim.dop.maps import dop_map, summarize

router = APIRouter(prefix="/api/dop", tags=["dop"])
MAX_GRID = 200


@lru_cache(maxsize=1)
def _setup():
    cfg = load_camera_file()
    return cfg, CameraArray.from_config(cfg)


@router.get("/map")
def dop_map_at(height_m: float = Query(1.2, ge=-3.0, le=3.7, description="height of the horizontal grid, m"),
               ideal: bool = Query(False, description="ignore the cameras' field of view"),
               model: Literal["pseudorange", "bearing"] = "pseudorange",
               n: int = Query(41, ge=5, le=MAX_GRID, description="grid points per side over the flyable zone")):
    """PDOP/HDOP/VDOP and visible-camera counts over the flyable zone, with zone statistics."""
    cfg, cams = _setup()
    z = cfg.flyable_zone
    xs, ys = np.linspace(*z.x_m, n), np.linspace(*z.y_m, n)
    m = dop_map(cams, xs, ys, height_m, model=model, ideal=ideal)
    def grid(a):
        a = np.asarray(a, float)
        return [[None if not np.isfinite(v) else round(float(v), 4) for v in row] for row in a]
    return {"height_m": height_m, "model": model, "ideal": ideal, "x_m": xs.round(4).tolist(), "y_m": ys.round(4).tolist(),
            "pdop": grid(m.result.pdop), "hdop": grid(m.result.hdop), "vdop": grid(m.result.vdop),
            "visible_cameras": np.asarray(m.result.count).astype(int).tolist(), "stats": summarize(m.result)}
