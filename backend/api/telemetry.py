"""Telemetry over a WebSocket: the latest snapshot to every browser at telemetry_rate_hz.

Each client has its own task and only ever receives the newest snapshot, so a
slow client gets fewer frames (nothing queues up), a vanished one is dropped
after a send timeout, and neither can reach the control loop, which runs on
its own thread and never awaits a socket.
"""
from __future__ import annotations

import asyncio
import json
import math

import numpy as np
from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from backend.session import TRUTH_FIELDS

router = APIRouter(tags=["telemetry"])
SEND_TIMEOUT_S = 2.0
# measured (motion capture, sonar, onboard estimates) and commanded; the truth only for a simulated vehicle
HISTORY_FIELDS = ["t", "mocap_x", "mocap_y", "mocap_z", "cmd_x", "cmd_y", "cmd_z", "sonar", "est_roll", "est_pitch",
                  "mocap_yaw", "cmd_roll", "cmd_pitch", "cmd_yaw", "pwm1", "pwm2", "pwm3", "pwm4"]


@router.websocket("/ws/telemetry")
async def telemetry(ws: WebSocket):
    await ws.accept()
    state = ws.app.state.qball
    period = 1.0 / state.settings.telemetry_rate_hz
    loop = asyncio.get_running_loop()
    next_t = loop.time()
    try:
        while True:
            snap = state.session.snapshot()
            if snap is not None:
                await asyncio.wait_for(ws.send_text(json.dumps(snap)), SEND_TIMEOUT_S)
            next_t += period
            delay = next_t - loop.time()
            if delay < -period:
                next_t = loop.time()      # fell behind (slow client): keep the newest, drop the rest
            await asyncio.sleep(max(0.0, delay))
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
