"""DOP maps of the motion-capture cameras (thesis chapter V) for the console and the 3D view.

Computed in a worker process (backend/workers.py), never beside the control loop."""
from __future__ import annotations

import asyncio
from typing import Literal

from fastapi import APIRouter, Query

from backend import workers
from backend.api.deps import StateDep

router = APIRouter(prefix="/api/dop", tags=["dop"])
MAX_GRID = 200


@router.get("/map")
async def dop_map_at(state: StateDep,height_m: float = Query(1.2, ge=-3.0, le=3.7, description="height of the horizontal grid, m"),
                     ideal: bool = Query(False, description="ignore the cameras' field of view"),
                     model: Literal["pseudorange", "bearing"] = "pseudorange",
                     n: int = Query(41, ge=5, le=MAX_GRID, description="grid points per side over the flyable zone")):
    """PDOP/HDOP/VDOP and visible-camera counts over the flyable zone, with zone statistics."""
    return await asyncio.wrap_future(workers.submit(state.settings, workers.dop_job, height_m, ideal, model, n))
