"""Background recording: rows handed over without blocking, formatted and written by a thread (recording.md format).

The 200 Hz loop must never wait on a disk, nor spend its tick formatting text
(a CSV row is about 50 numbers through `repr`), so `put` only appends the row to
a queue.  A writer thread takes what has queued, formats it in one batch into a
`sim.recording.RecordingWriter` (gzip-compressed when the name ends in .gz) and
flushes at least every `flush_s`: a gzip sync flush, so a killed process leaves
a file readable up to that point (sim.recording reads a stream cut short).
`close` writes what is queued and closes the file; a write error stops the
writer and is kept in `error` (the reason) / `errno` for the loop to report.
"""
from __future__ import annotations

import queue
import threading
import time
from pathlib import Path

import numpy as np

from sim.recording import RecordingWriter

_STOP = None
BATCH_WAIT_S = 0.25       # rows gather this long between batches (50 at 200 Hz): formatting cost is per batch


class BackgroundRecorder:
    def __init__(self, path: str | Path, names: list[str], meta: dict | None = None, flush_s: float = 1.0):
        self.path = Path(path)
        self.names = list(names)
        self.flush_s = flush_s
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._writer = RecordingWriter(self.path, self.names, meta, flush_every=2**62)   # flushed here, by time
        self.rows = 0
        self.error = ""
        self.errno: int | None = None
        self._thread = threading.Thread(target=self._run, name=f"recorder-{self.path.name}", daemon=True)
        self._thread.start()

    def put(self, row: np.ndarray) -> None:
        """Queue one row (len(names) values, an array the caller no longer changes); never blocks."""
        self._q.put(row)

    def write_rows(self, rows: np.ndarray) -> None:
        """On the writer thread: one batch into the file."""
        self._writer.write_rows(rows)

    def _take(self) -> tuple[list, bool]:
        """(rows queued, stop asked): waits up to flush_s for the first row."""
        batch = []
        try:
            item = self._q.get(timeout=self.flush_s)
            while item is not _STOP:
                batch.append(item)
                item = self._q.get_nowait()
            return batch, True
        except queue.Empty:
            return batch, False

    def _run(self) -> None:
        last_flush = time.monotonic()
        try:
            while True:
                batch, stop = self._take()
                if batch:
                    self.write_rows(np.vstack(batch))
                    self.rows += len(batch)
                now = time.monotonic()
                if stop or now - last_flush >= self.flush_s - BATCH_WAIT_S:     # synced at least every flush_s
                    self._writer.flush()
                    last_flush = now
                if stop:
                    return
                time.sleep(BATCH_WAIT_S)
        except Exception as e:  # noqa: BLE001 - report, do not take the flight down with the disk
            self.error = f"{getattr(e, 'strerror', None) or e}"
            self.errno = getattr(e, "errno", None)
        finally:
            try:
                self._writer.close()
            except OSError as e:
                if not self.error:
                    self.error = f"{self.path.name} ended short: {e.strerror or e}"
                    self.errno = e.errno

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def close(self, timeout_s: float = 10.0) -> None:
        """Write what is queued, then close the file (idempotent)."""
        if self._thread.is_alive():
            self._q.put(_STOP)
            self._thread.join(timeout_s)
