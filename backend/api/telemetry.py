"""Telemetry over a WebSocket: the latest snapshot to every browser at telemetry_rate_hz (backend/broadcast.py)."""
from __future__ import annotations

import asyncio
import math

import numpy as np
from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from backend.broadcast import hub_for

router = APIRouter(tags=["telemetry"])
HISTORY_FIELDS = ["t", "true_x", "true_y", "true_z", "cmd_x", "cmd_y", "cmd_z", "sonar", "true_roll", "true_pitch",
                  "true_yaw", "cmd_roll", "cmd_pitch", "cmd_yaw", "pwm1", "pwm2", "pwm3", "pwm4"]


@router.websocket("/ws/telemetry")
async def telemetry(ws: WebSocket):
    await ws.accept()
    try:
        await hub_for(ws.app.state.qball).serve(ws)
    except (WebSocketDisconnect, asyncio.TimeoutError, RuntimeError):
        pass


def history_json(session, seconds: float) -> dict:
    """Recent telemetry history for charts: {field: [values]}, NaN as null."""
    h = session.history()
    if len(h):
        h = h[h[:, session.col["t"]] >= h[-1, session.col["t"]] - seconds]
    out = {}
    for f in HISTORY_FIELDS:
        col = h[:, session.col[f]] if len(h) else np.zeros(0)
        out[f] = [None if math.isnan(v) else round(float(v), 5) for v in col]
    return out
