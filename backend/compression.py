"""Finished recordings compressed to .csv.gz (a 17 minute flight is about 150 MB as plain CSV, a third of it gzipped).

The vehicle loop streams each flight to plain CSV (cheap on the 200 Hz thread,
flushed every second so a killed server loses at most that second).  Once a
file is finished it is compressed here, on a worker thread, atomically (the
.gz is written beside it and renamed, then the CSV removed), so a reader sees
one or the other, never half.  A file is finished when this process no longer
has it open and it has not changed for a while: that covers the session's
recordings and the link's, which the server does not name to us.

Names stay stable for clients: a request for `NAME.csv` finds `NAME.csv.gz`.
"""
from __future__ import annotations

import gzip
import os
import shutil
import stat
import threading
import time
from pathlib import Path

RECORDING_SUFFIXES = (".csv", ".csv.gz")
MIN_AGE_S = 10.0
PERIOD_S = 15.0


def is_recording_name(name: str) -> bool:
    return name.endswith(RECORDING_SUFFIXES)


def _regular(p: Path) -> bool:
    """A regular file itself, not a symlink to one (a link in the folder must not serve /etc/passwd)."""
    try:
        return stat.S_ISREG(p.lstat().st_mode)
    except OSError:
        return False


def list_recordings(folder: Path) -> list[Path]:
    """Recordings in the folder, newest name first (names start with their time stamp)."""
    files = [p for p in Path(folder).iterdir() if _regular(p) and is_recording_name(p.name)] if Path(folder).is_dir() else []
    return sorted(files, key=lambda p: p.name, reverse=True)


def resolve(folder: Path, name: str) -> Path | None:
    """The file a recording name means: NAME itself, or its compressed form once archived."""
    folder = Path(folder)
    for cand in (name, name + ".gz") if name.endswith(".csv") else (name,):
        f = folder / cand
        if _regular(f):
            return f
    if name.endswith(".csv.gz") and _regular(folder / name[:-3]):
        return folder / name[:-3]
    return None


def _open_here() -> set[str] | None:
    """Paths this process has open (Linux); None where that cannot be known."""
    fd_dir = Path("/proc/self/fd")
    if not fd_dir.is_dir():
        return None
    out = set()
    for fd in os.listdir(fd_dir):
        try:
            out.add(os.readlink(fd_dir / fd))
        except OSError:
            continue
    return out


def compress_finished(folder: Path, active: set[str] = frozenset(), min_age_s: float = MIN_AGE_S,
                      now: float | None = None) -> list[Path]:
    """Compress every finished .csv in the folder; returns the .csv.gz files written."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    open_now = _open_here()
    now = time.time() if now is None else now
    done = []
    for csv in sorted(folder.glob("*.csv")):
        if csv.name in active:
            continue
        try:
            st = csv.stat()
        except FileNotFoundError:
            continue
        if now - st.st_mtime < min_age_s:
            continue     # still being written (flushed every second), or just closed
        if open_now is not None and str(csv.resolve()) in open_now:
            continue
        gz = csv.with_name(csv.name + ".gz")
        part = csv.with_name(csv.name + ".gz.part")
        try:
            with open(csv, "rb") as src, gzip.open(part, "wb", compresslevel=6) as dst:
                shutil.copyfileobj(src, dst, 1 << 20)
            if csv.stat().st_mtime != st.st_mtime:     # written to meanwhile: not finished after all
                part.unlink(missing_ok=True)
                continue
            os.replace(part, gz)
            os.utime(gz, (st.st_atime, st.st_mtime))   # the flight's time, not the archiving's
            csv.unlink()
            done.append(gz)
        except OSError:
            part.unlink(missing_ok=True)   # disk full or file gone: keep the CSV, try again later
    return done


class Archiver:
    """Runs compress_finished every PERIOD_S seconds on a daemon thread."""

    def __init__(self, folder: Path, active=lambda: set(), period_s: float = PERIOD_S):
        self.folder = Path(folder)
        self.active = active
        self.period_s = period_s
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="recording-archiver", daemon=True)

    def start(self) -> "Archiver":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=10)

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            try:
                compress_finished(self.folder, self.active())
            except Exception:  # noqa: BLE001 - archiving is housekeeping: never take the server down
                pass
