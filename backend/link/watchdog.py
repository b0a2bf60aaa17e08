"""Link watchdog: the link is lost when no valid message arrived for a set time.

Times are wall-clock seconds from `time.monotonic()`.  The owner passes the
time of the last accepted message (or None before the first); the watchdog
only judges and counts how often a healthy link was declared lost, so the same
class serves the ground station (telemetry) and the emulator (commands).
"""
from __future__ import annotations


class Watchdog:
    def __init__(self, timeout_s: float):
        if not timeout_s > 0:
            raise ValueError(f"watchdog timeout must be > 0 s (got {timeout_s})")
        self.timeout_s = float(timeout_s)
        self.lost_events = 0      # healthy -> lost transitions
        self._ok = False

    def check(self, last_valid_s: float | None, now_s: float) -> bool:
        """True while the last valid message is at most timeout_s old."""
        ok = last_valid_s is not None and now_s - last_valid_s <= self.timeout_s
        if self._ok and not ok:
            self.lost_events += 1
        self._ok = ok
        return ok

    @property
    def ok(self) -> bool:
        return self._ok
