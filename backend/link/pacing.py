"""Real-time pacing of a fixed-rate loop, and the timing statistics a soak reports.

`PacedLoop` sleeps to absolute deadlines (period_s apart, wall clock), so
jitter does not accumulate into drift.  A loop that falls further behind than
max_lag_s (a stall: swap, a debugger, a loaded machine) skips ahead instead of
running a burst of back-to-back ticks, and counts the skipped periods.
"""
from __future__ import annotations

import time

import numpy as np


REPORT_OVER_S = (0.02, 0.05, 0.2)   # reported: how many samples exceeded these (0.2 s: the default watchdog)


class TimingStats:
    """Durations (s) summarised as mean, p99 and worst (reported in ms), in constant memory.

    Mean and worst are exact; p99 comes from a histogram with log-spaced bins
    2.3 % wide (100 per decade, 0.1 us .. 10 s), good enough for a soak report
    and bounded however long the loop runs.
    """

    _EDGES = np.logspace(-7, 1, 801)

    def __init__(self):
        self._hist = np.zeros(self._EDGES.size + 1, dtype=np.int64)
        self.n = 0
        self._sum = 0.0
        self._max = 0.0

    def add(self, seconds: float) -> None:
        seconds = float(seconds)
        self._hist[int(np.searchsorted(self._EDGES, seconds))] += 1
        self.n += 1
        self._sum += seconds
        if seconds > self._max:
            self._max = seconds

    def __len__(self) -> int:
        return self.n

    def percentile(self, q: float) -> float:
        """Upper edge of the bin holding the q-th percentile, s."""
        if self.n == 0:
            return float("nan")
        k = int(np.searchsorted(np.cumsum(self._hist), q / 100.0 * self.n))
        return float(self._EDGES[min(k, self._EDGES.size - 1)])

    def count_over(self, seconds: float) -> int:
        """Samples longer than `seconds` (to the bin: 2.3 %)."""
        return int(self._hist[int(np.searchsorted(self._EDGES, seconds)) + 1:].sum())

    def summary(self) -> dict:
        if self.n == 0:
            return {"n": 0}
        out = {"n": self.n, "mean_ms": self._sum / self.n * 1e3,
               "p99_ms": min(self.percentile(99), self._max) * 1e3, "max_ms": self._max * 1e3}
        for s in REPORT_OVER_S:
            out[f"over_{s * 1e3:g}ms"] = self.count_over(s)
        return out


class PacedLoop:
    def __init__(self, period_s: float, max_lag_s: float, clock=time.perf_counter, sleep=time.sleep):
        self.period = float(period_s)
        self.max_lag = float(max_lag_s)
        self.clock, self.sleep = clock, sleep
        self.skipped_periods = 0
        self.work = TimingStats()      # time spent in the loop body
        self.interval = TimingStats()  # start-to-start time of consecutive ticks
        self._next = None
        self._started = None

    def begin(self) -> None:
        """Mark the start of a tick's work."""
        now = self.clock()
        if self._started is not None:
            self.interval.add(now - self._started)
        else:
            self._next = now
        self._started = now

    def end(self) -> None:
        """Mark the end of the tick's work, then sleep until the next deadline."""
        now = self.clock()
        self.work.add(now - self._started)
        self._next += self.period
        if self._next > now:
            self.sleep(self._next - now)
        elif now - self._next > self.max_lag:
            self.skipped_periods += int((now - self._next) / self.period)
            self._next = now
