"""Telemetry over a WebSocket: the latest snapshot to every browser at telemetry_rate_hz (backend/broadcast.py)."""
from __future__ import annotations

import asyncio
import math

import numpy as np
from fastapi import APIRouter, Query, WebSocket, WebSocketDisconnect

from backend.api.deps import VEHICLE, VEHICLE_RESPONSES, StateDep
from backend.station_log import recent_json

from backend.broadcast import hub_for
from backend.session import TRUTH_FIELDS, telemetry_fields

router = APIRouter(tags=["telemetry"])
# measured (motion capture, sonar, onboard estimates) and commanded, slots of the log row (sim.flight.LOG_ROW:
# "pwm", one per rotor of the vehicle); the truth only for a simulated vehicle
HISTORY_SLOTS = ("t", "mocap_x", "mocap_y", "mocap_z", "cmd_x", "cmd_y", "cmd_z", "sonar", "est_roll", "est_pitch",
                 "mocap_yaw", "cmd_roll", "cmd_pitch", "cmd_yaw", "pwm")


@router.websocket("/ws/telemetry")
async def telemetry(ws: WebSocket, state: StateDep):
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
    for f in telemetry_fields(session.log_layout, session.source == "sim", HISTORY_SLOTS):
        col = h[:, session.col[f]] if len(h) else np.zeros(0)
        out[f] = [None if math.isnan(v) else round(float(v), 5) for v in col]
    return out


@router.get("/api/events")
def events(state: StateDep,after: int = Query(0, ge=0, description="only the messages numbered above this")):
    """The station's message log, every vehicle's, oldest first: who did what (`operator`; null for what the
    vehicle or the station did on its own), numbered (`seq`), so a console asks for what it has not seen."""
    return {"events": state.events.since(after)}


@router.get("/api/telemetry/recent", dependencies=[VEHICLE], responses=VEHICLE_RESPONSES)
def recent(state: StateDep,seconds: float = Query(300.0, gt=0, le=3600)):
    """The last minutes of this vehicle's telemetry kept by the station (`console.history_s` at
    `console.history_rate_hz`), as columns: a reloaded console restores its charts and ground track."""
    c = state.settings.console
    return {"rate_hz": c.history_rate_hz,
            **recent_json(state.watcher.rings[state.vehicle_name], min(seconds, c.history_s), c.history_rate_hz)}
