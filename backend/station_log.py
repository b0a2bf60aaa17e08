"""The station's memory for its consoles: the message log (who did what, per vehicle) and the last minutes of
telemetry, so a reloaded page restores its log, charts and ground track, and every console sees what the
others did (a landing from another tab is in the pilot's log too).

- `EventLog`: a bounded list of numbered messages (`settings.console.events_kept`), each with the vehicle,
  the operator (the control lease's holder, or the name the console sends as `X-Operator`), a level and the
  words.  Commands write theirs in the routes; what the vehicle did on its own (took off, landed and why,
  aborted, a station interlock) is written by the watcher below.  Consoles read `GET /api/events?after=N`.
- `TelemetryRing`: per vehicle, the snapshots of the last `console.history_s` seconds at
  `console.history_rate_hz`.
- `StationWatcher`: one thread that samples every session's `snapshot()` at that rate (the snapshot the
  loop already publishes; nothing runs in the loop's tick) into the rings and turns state changes into
  messages.  The 3D view draws its trails from the rings too.
"""
from __future__ import annotations

import collections
import datetime as _dt
import itertools
import re
import threading
import time

import numpy as np

from sim.airframe import MAX_ROTORS

# the snapshot fields a reloaded console needs for its charts, map and progress (and nothing bigger)
# (the motor commands: as many as the vehicle has rotors, pwm1..pwmN of its log row, sim.flight.LOG_ROW)
RING_FIELDS = ("t", "mocap_x", "mocap_y", "mocap_z", "mocap_roll", "mocap_pitch", "mocap_yaw", "sonar",
               "est_roll", "est_pitch", "cmd_x", "cmd_y", "cmd_z", "cmd_yaw", "cmd_roll", "cmd_pitch",
               "cmd_z_sigmoid", "battery_v", "fsm_state", "wp_index", "guidance",
               "true_x", "true_y", "true_z", "true_roll", "true_pitch", "true_yaw")
ROTOR_FIELDS = tuple(f"pwm{i + 1}" for i in range(MAX_ROTORS))
TEXT_FIELDS = ("recording", "mission", "source")
OPERATOR_RE = re.compile(r"[^\w .@-]")
MAX_OPERATOR_CHARS = 64
LAND_WORDS = {"throttle_down": "the throttle went down", "land_command": "a land command",
              "mission_end": "the mission ended", "mocap_lost": "motion capture was lost",
              "link_timeout": "the link timed out"}


class EventLog:
    """Numbered messages, oldest dropped first; safe from any thread."""

    def __init__(self, maxlen: int):
        self._events: collections.deque = collections.deque(maxlen=maxlen)
        self._seq = itertools.count(1)
        self._lock = threading.Lock()

    def add(self, text: str, vehicle: str | None = None, operator: str | None = None, level: str = "info") -> dict:
        with self._lock:
            e = {"seq": next(self._seq), "time": _dt.datetime.now().isoformat(timespec="seconds"),
                 "vehicle": vehicle, "operator": operator, "level": level, "text": text}
            self._events.append(e)
            return e

    def since(self, after: int = 0) -> list[dict]:
        with self._lock:
            return [e for e in self._events if e["seq"] > after]


class TelemetryRing:
    """One vehicle's recent snapshots (RING_FIELDS and TEXT_FIELDS only), at most `maxlen` of them."""

    def __init__(self, maxlen: int):
        self.rows: collections.deque = collections.deque(maxlen=maxlen)

    def add(self, snap: dict) -> None:
        row = {k: snap.get(k) for k in RING_FIELDS + TEXT_FIELDS}
        for k in ROTOR_FIELDS:
            if k not in snap:
                break
            row[k] = snap[k]
        self.rows.append(row)

    def last(self, n: int) -> list[dict]:
        rows = list(self.rows)
        return rows[-n:] if n > 0 else []

    def since_clock_start(self, seconds: float) -> list[dict]:
        """The rows of the current clock (a fresh vehicle starts at t = 0 again) within `seconds` of the last."""
        rows = list(self.rows)
        out = []
        last_t = None
        for r in reversed(rows):
            t = r["t"] if r["t"] is not None else 0.0
            if last_t is not None and t > last_t:
                break                         # the clock went back here: an earlier flight's vehicle
            if rows[-1]["t"] is not None and t < rows[-1]["t"] - seconds:
                break
            out.append(r)
            last_t = t
        return out[::-1]

    def track(self, seconds: float, names=("mocap_x", "mocap_y", "mocap_z")) -> np.ndarray:
        """(n, 3) positions in W (m) of the last `seconds`, where all three are known."""
        rows = self.since_clock_start(seconds)
        pts = np.array([[np.nan if r[k] is None else r[k] for k in names] for r in rows], float).reshape(-1, 3)
        return pts[np.isfinite(pts).all(axis=1)]


def operator_of(request) -> str | None:
    """Who sent this request: the control lease's holder when it carries the lease, else the name its console
    sends (`X-Operator`, cleaned), else None."""
    state = request.app.state.qball
    lease = request.headers.get("x-control-lease")
    held = state.authority.holder_of(lease) if lease else None
    if held:
        return held
    name = OPERATOR_RE.sub("", request.headers.get("x-operator", ""))[:MAX_OPERATOR_CHARS].strip()
    return name or None


def log_event(state, text: str, request=None, level: str = "info", vehicle: str | None = "") -> dict | None:
    """Write a message in the station's log: the vehicle of `state` (its scope) unless named, the operator
    of `request`."""
    log = getattr(state, "events", None)
    if log is None:
        return None
    who = operator_of(request) if request is not None else None
    return log.add(text, state.session.name if vehicle == "" else vehicle, who, level)


def flat_patch(patch: dict, prefix: str = "") -> str:
    """{"position": {"kp": 2}} -> "position.kp = 2" (a gain change in the log's words)."""
    parts = []
    for k, v in patch.items():
        if isinstance(v, dict):
            parts.append(flat_patch(v, f"{prefix}{k}."))
        else:
            parts.append(f"{prefix}{k} = {v}")
    return ", ".join(parts)


class StationWatcher:
    """Samples each session's snapshot into its ring; writes what the vehicle did on its own into the log."""

    def __init__(self, state):
        c = state.settings.console
        self.state = state
        self.period = 1.0 / c.history_rate_hz
        n = int(c.history_s * c.history_rate_hz)
        self.rings = {name: TelemetryRing(n) for name in state.sessions}
        self._last: dict[str, dict] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="station-watcher", daemon=True)

    def start(self) -> "StationWatcher":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2)

    def sample(self) -> None:
        """One pass over the vehicles (the thread's body; tests may call it)."""
        for name, s in self.state.sessions.items():
            snap = s.snapshot()
            if snap is None:
                continue
            prev = self._last.get(name)
            if prev is not None and snap is prev:
                continue
            self.rings[name].add(snap)
            if prev is not None:
                self._changes(name, prev, snap)
            self._last[name] = snap

    def _changes(self, name: str, a: dict, b: dict) -> None:
        log = self.state.events
        st_a, st_b = a.get("fsm_state_name"), b.get("fsm_state_name")
        same_flight = a.get("recording") == b.get("recording") or b.get("recording") is None
        if st_a != st_b and same_flight:
            if st_b == "take_off":
                log.add(f"{name}: taking off" + (f" ({b['mission']})" if b.get("mission") else ""), name, None)
            elif st_b == "landed":
                why = LAND_WORDS.get(b.get("land_reason_name") or "", "")
                log.add(f"{name}: landed" + (f" ({why})" if why else ""), name, None)
            elif st_b == "aborted":
                log.add(f"{name}: aborted, motors off", name, None, "warn")
            elif st_b == "landing" and b.get("land_reason_name") in ("mocap_lost", "link_timeout"):
                log.add(f"{name}: landing on its own: {LAND_WORDS[b['land_reason_name']]}", name, None, "warn")
        told = b.get("interlock")
        if told and told != a.get("interlock"):
            log.add(f"{name}: station: {told}", name, None, "warn")

    def _run(self) -> None:
        next_t = time.monotonic()
        while not self._stop.is_set():
            try:
                self.sample()
            except Exception:  # noqa: BLE001 - the console's memory must never stop the station
                pass
            next_t += self.period
            delay = next_t - time.monotonic()
            if delay < -self.period:
                next_t = time.monotonic()
            self._stop.wait(max(0.0, delay))


def recent_json(ring: TelemetryRing, seconds: float, rate_hz: float) -> dict:
    """The ring's last `seconds` (sampled at rate_hz) as columns, NaN as null; a console takes its charts from
    the rows of the latest vehicle clock and its ground track from the rows of the latest recording."""
    rows = ring.last(int(round(seconds * rate_hz)))
    rotors = tuple(k for k in ROTOR_FIELDS if rows and k in rows[-1])
    out: dict = {k: [r.get(k) for r in rows] for k in RING_FIELDS + rotors + TEXT_FIELDS}
    for k in RING_FIELDS + rotors:
        out[k] = [None if v is None or v != v else round(float(v), 5) for v in out[k]]
    return out
