"""Background recording: rows handed over without blocking, written by a thread (recording.md format).

The 200 Hz loop must never wait on a disk, so `put` only appends to a queue;
a writer thread streams the rows into a `sim.recording.RecordingWriter`,
flushing whenever the queue runs empty, so everything before a fault (or a
kill) is on disk and the file stays readable.
"""
from __future__ import annotations

import queue
import threading
from pathlib import Path

import numpy as np

from sim.recording import RecordingWriter

_STOP = None


class BackgroundRecorder:
    def __init__(self, path: str | Path, names: list[str], meta: dict | None = None):
        self.path = Path(path)
        self.names = list(names)
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self._writer = RecordingWriter(self.path, self.names, meta)
        self.rows = 0
        self.error = ""
        self._thread = threading.Thread(target=self._run, name=f"recorder-{self.path.name}", daemon=True)
        self._thread.start()

    def put(self, row: np.ndarray) -> None:
        """Queue one row (len(names) values); never blocks."""
        self._q.put(row)

    def _run(self) -> None:
        try:
            while True:
                item = self._q.get()
                batch = []
                while item is not _STOP:
                    batch.append(item)
                    try:
                        item = self._q.get_nowait()
                    except queue.Empty:
                        break
                if batch:
                    self._writer.write_rows(np.vstack(batch))
                    self.rows += len(batch)
                    self._writer.flush()
                if item is _STOP:
                    return
        except Exception as e:  # noqa: BLE001 - report, do not take the flight down with the disk
            self.error = f"recording to {self.path} failed: {e}"
        finally:
            self._writer.close()

    def close(self, timeout_s: float = 10.0) -> None:
        """Write what is queued, then close the file (idempotent)."""
        if self._thread.is_alive():
            self._q.put(_STOP)
            self._thread.join(timeout_s)
