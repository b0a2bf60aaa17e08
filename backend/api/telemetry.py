"""Telemetry over a WebSocket: the latest snapshot to every browser at telemetry_rate_hz (backend/broadcast.py)."""
from __future__ import annotations

import asyncio
import math

import numpy as np
from fastapi import APIRouter, Depends, WebSocket, WebSocketDisconnect

from backend.api.deps import get_state

from backend.broadcast import hub_for
from backend.session import TRUTH_FIELDS

router = APIRouter(tags=["telemetry"])
# measured (motion capture, sonar, onboard estimates) and commanded; the truth only for a simulated vehicle
HISTORY_FIELDS = ["t", "mocap_x", "mocap_y", "mocap_z", "cmd_x", "cmd_y", "cmd_z", "sonar", "est_roll", "est_pitch",
                  "mocap_yaw", "cmd_roll", "cmd_pitch", "cmd_yaw", "pwm1", "pwm2", "pwm3", "pwm4"]


@router.websocket("/ws/telemetry")
async def telemetry(ws: WebSocket, state=Depends(get_state)):
    """`?vehicle=NAME` streams that vehicle's telemetry (default the first)."""
    await ws.accept()
    try:
        await hub_for(state).serve(ws)
    except (WebSocketDisconnect, asyncio.TimeoutError, RuntimeError):
        pass


def history_json(session, seconds: float) -> dict:
    """Recent telemetry history for charts: {field: [values]}, NaN as null; `source` says "sim" or "link"."""
    h = session.history()
    if len(h):
        h = h[h[:, session.col["t"]] >= h[-1, session.col["t"]] - seconds]
    out = {"source": session.source}
    for f in HISTORY_FIELDS + (TRUTH_FIELDS if session.source == "sim" else []):
        col = h[:, session.col[f]] if len(h) else np.zeros(0)
        out[f] = [None if math.isnan(v) else round(float(v), 5) for v in col]
    return out
