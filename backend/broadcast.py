"""Telemetry to every browser: one JSON encoding per frame, shared by all WebSocket clients.

A producer task (one per server, started with the first client) takes the
session's newest snapshot at telemetry_rate_hz, encodes it once and wakes the
clients.  Each client's task sends the newest frame when its previous send has
gone out, so a slow client skips frames (nothing queues up) and a client that
never reads is dropped after SEND_TIMEOUT_S; none of them can slow the others,
and none can reach the control loop, a thread that never awaits a socket.
"""
from __future__ import annotations

import asyncio
import json
import weakref

SEND_TIMEOUT_S = 2.0


class TelemetryHub:
    def __init__(self, session, rate_hz: float):
        self.session = session
        self.period = 1.0 / rate_hz
        self.frame: str | None = None
        self.seq = 0
        self.clients = 0
        self.encoded = 0                # frames encoded (one per period with a new row, whatever the client count)
        self._new = asyncio.Event()
        self._task: asyncio.Task | None = None

    async def _produce(self) -> None:
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        last = None
        while self.clients:
            snap = self.session.snapshot()
            if snap is not None and snap is not last:
                last = snap
                self.frame = json.dumps(snap)
                self.seq += 1
                self.encoded += 1
                woken, self._new = self._new, asyncio.Event()
                woken.set()
            next_t += self.period
            delay = next_t - loop.time()
            if delay < -self.period:
                next_t = loop.time()      # the event loop was held up: carry on from now
            await asyncio.sleep(max(0.0, delay))
        self._task = None

    async def serve(self, ws) -> None:
        """Send frames to one client until it goes away or stops reading."""
        self.clients += 1
        if self._task is None:
            self._task = asyncio.get_running_loop().create_task(self._produce())
        seen = 0
        try:
            while True:
                if self.seq == seen:
                    await self._new.wait()
                seen = self.seq
                await _send(ws, self.frame)
        finally:
            self.clients -= 1


async def _send(ws, text: str) -> None:
    """ws.send_text within SEND_TIMEOUT_S (asyncio.TimeoutError beyond).  Not asyncio.wait_for: on Python
    3.10-3.11 it can swallow a cancellation that arrives as the send completes, leaving the task running."""
    send = asyncio.ensure_future(ws.send_text(text))
    try:
        done, _ = await asyncio.wait({send}, timeout=SEND_TIMEOUT_S)
    except asyncio.CancelledError:
        send.cancel()
        raise
    if not done:
        send.cancel()
        raise asyncio.TimeoutError()
    send.result()


def hub_for(state) -> TelemetryHub:
    """The hub of this vehicle's session on this server's event loop (one per vehicle; tests run several apps,
    each on its own loop, on one state)."""
    hubs = state.extras.setdefault("telemetry_hubs", weakref.WeakKeyDictionary())
    per_loop = hubs.setdefault(asyncio.get_running_loop(), {})
    hub = per_loop.get(state.session.name)
    if hub is None or hub.session is not state.session:
        hub = per_loop[state.session.name] = TelemetryHub(state.session, state.settings.telemetry_rate_hz)
    return hub
