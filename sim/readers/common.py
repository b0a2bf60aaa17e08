"""What every reader shares: the error type, the vehicle's rotor mapping, frames, notes, the output shape.

Output (docs/spec/recording.md): `t` s; `pwm1..pwmN` per rotor in the vehicle file's rotor order
and native command unit; `gyro_*` rad/s and `acc_*` m/s^2 (specific force) in B = x forward, y left,
z up; `mocap_*` m in W = x North, y West, z Up; `mocap_roll/pitch/yaw` rad in model.md's yaw-pitch-roll
convention (positive roll right side down, pitch nose down, yaw nose left); `battery_v` V.
"""
from __future__ import annotations

import math
import zlib
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Callable

import numpy as np

from sim.recording import GZIP_MAGIC, MAX_ROWS, MAX_TEXT_BYTES, Recording, RecordingError

G0_M_S2 = 9.80665      # the "g" of accelerometer logs: standard gravity, the sensor's unit, not local gravity

# the recording.md columns first, in this order; any other column follows
STANDARD_ORDER = ["t", "gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z", "mocap_x", "mocap_y", "mocap_z",
                  "mocap_roll", "mocap_pitch", "mocap_yaw", "sonar", "battery_v", "mag_heading"]


class ReaderError(RecordingError):
    """A file a reader cannot turn into a recording, or a mapping the vehicle file does not give."""


HEAD_BYTES = 4096            # what a reader's sniff sees of the file ...
GZ_HEAD_BYTES = 1 << 16      # ... and of a gzip file's start, decompressed (at most this many bytes in and out)


@dataclass(frozen=True)
class Limits:
    """The budgets of one read: rows, bytes of text, and the columns the caller requires (None: recording.md's)."""

    max_rows: int = MAX_ROWS
    max_bytes: int = MAX_TEXT_BYTES
    require: list[str] | None = None


class Head:
    """The start of a file, as every reader's `sniff` sees it: bounded, read once, decoded once.

    `raw` is the first HEAD_BYTES bytes; `text` the start as UTF-8 (a gzip file's decompressed start);
    `names` the CSV header's column names after `#` metadata lines.  `text` and `names` raise
    ReaderError with the reason when the start is not text or has no complete header line: the
    door reports it when no reader claims the file.
    """

    def __init__(self, path: Path, raw: bytes):
        self.path, self.raw = path, raw

    @property
    def gzip(self) -> bool:
        return self.raw[:2] == GZIP_MAGIC

    @cached_property
    def _text_bytes(self) -> bytes:
        if not self.gzip:
            return self.raw
        # a decompressor, not gzip.open: a stream cut short still shows its header line
        try:
            with open(self.path, "rb") as f:
                return zlib.decompressobj(16 + zlib.MAX_WBITS).decompress(f.read(GZ_HEAD_BYTES), GZ_HEAD_BYTES)
        except zlib.error as e:
            raise ReaderError(f"{self.path}: a gzip file that cannot be decompressed: {e}") from None

    @cached_property
    def text(self) -> str:
        b = self._text_bytes
        try:
            return b.decode("utf-8")
        except UnicodeDecodeError as e:
            if e.start < len(b) - 4:         # not just a multi-byte character cut by the sample
                raise ReaderError(f"{self.path}: not a log format we read (binary, no known magic bytes)") from None
            return b[:e.start].decode("utf-8")

    @cached_property
    def names(self) -> list[str]:
        text = self.text
        lines = text.splitlines()
        for i, line in enumerate(lines):
            if line.startswith("#") or not line.strip():
                continue
            # a header line cut by the sample size is not a header we can judge
            if i == len(lines) - 1 and not text.endswith("\n"):
                break
            return [n.strip() for n in line.split(",")]
        where = " after decompression" if self.gzip else ""
        raise ReaderError(f"{self.path}: no complete CSV header line in its first {len(self._text_bytes)} bytes{where}")


@dataclass(frozen=True)
class Reader:
    """What a reader module declares as `READER`; `sim.readers` discovers them (one module per format).

    name: the format's name (`--format`, `rec.meta["source_format"]`), the module's file name.
    what: the format in words, for messages ("a NanoBench log (a Crazyflie 2.1)").
    read: `read(path, vehicle)` -> Recording, or `read(path, vehicle, limits)` when `limits` is True.
    sniff: `sniff(head)` -> bool: is this file of this format?  From the bounded `Head` only.
    suffixes: the names its files usually end in (lower case): listed in messages, and a hint that
        orders the sniffing (a file is still read by its content, never by its name).
    priority: lower is sniffed first among readers of the same suffix rank; binary magic before text.
    vehicle: the vehicle file (configs/vehicle/) this format's logs always come from, or None.
    limits: whether `read` takes the row/byte budgets (a streaming reader); the door checks the
        others' file size and row count against them.
    signature: what the sniff looks for ("header t, pwm1.."), said when no reader claims a file.
    """

    name: str
    what: str
    read: Callable[..., Recording]
    sniff: Callable[["Head"], bool]
    suffixes: tuple[str, ...] = ()
    priority: int = 50
    vehicle: str | None = None
    limits: bool = False
    signature: str = ""       # what the sniff looks for, in words (named when no reader claims a file)


class Notes:
    """What a file lacks or how it was mapped: each sentence once, in the order first said."""

    def __init__(self):
        self._items: list[str] = []

    def add(self, text: str) -> None:
        if text not in self._items:
            self._items.append(text)

    def __iter__(self):
        return iter(self._items)

    def __len__(self):
        return len(self._items)

    def list(self) -> list[str]:
        return list(self._items)


class Vehicle:
    """A vehicle config and how to name it in an error ("vehicle file crazyflie21.yaml")."""

    def __init__(self, config, label: str | None = None):
        self.config = config
        self.label = label or f"vehicle '{config.name}'"


def rotor_log_names(vehicle: "Vehicle | None", path: Path, what: str) -> list[str]:
    """Each rotor's `log_name`, in rotor order; a clear error when the vehicle file does not say."""
    if vehicle is None:
        raise ReaderError(f"{path}: {what} has motor commands; give the vehicle file (--vehicle, e.g. "
                          f"configs/vehicle/crazyflie21.yaml) so its rotors' log_name map them to rotors")
    names = []
    for i, r in enumerate(vehicle.config.rotors):
        if not r.log_name:
            raise ReaderError(f"{vehicle.label}: rotors.{i}.log_name missing: cannot tell which log "
                              f"column drives rotor {i + 1} of {what} (is --vehicle the vehicle that flew it? "
                              f"e.g. configs/vehicle/crazyflie21.yaml)")
        names.append(r.log_name)
    if len(set(names)) != len(names):
        raise ReaderError(f"{vehicle.label}: rotors.*.log_name: the same name drives two rotors ({names})")
    return names


def euler_from_rotation(r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(roll, pitch, yaw) rad of body-to-world matrices r[..., 3, 3] (W z up, B x forward y left z up).

    model.md: world-to-body B = R_x(phi) R_y(theta) R_z(psi), so r = B^T has r[2,0] = -sin(theta),
    r[2,1] = sin(phi) cos(theta), r[2,2] = cos(phi) cos(theta), r[1,0] = cos(theta) sin(psi).
    """
    roll = np.arctan2(r[..., 2, 1], r[..., 2, 2])
    pitch = np.arcsin(np.clip(-r[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    return roll, pitch, yaw


def rotation_from_quaternion(w, x, y, z) -> np.ndarray:
    """Rotation matrices [n, 3, 3] of unit quaternions (scalar w), normalised here (logs round them)."""
    q = np.stack([np.asarray(a, float) for a in (w, x, y, z)], axis=-1)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = (q[..., k] for k in range(4))
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def stream_rate_hz(t: np.ndarray) -> float:
    """Median sample rate of a time series, Hz (NaN with fewer than two samples)."""
    dt = np.diff(np.asarray(t, float))
    dt = dt[dt > 0]
    return float(1.0 / np.median(dt)) if dt.size else math.nan


def hold_on_grid(t_grid: np.ndarray, t_src: np.ndarray, v_src: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The latest source sample at or before each grid time (NaN before the first), and a 0/1 mask of
    the grid rows where a sample arrived since the previous row (what a held value hides)."""
    idx = np.searchsorted(t_src, t_grid, side="right") - 1
    out = np.where(idx >= 0, np.asarray(v_src, float)[np.clip(idx, 0, None)], np.nan)
    fresh = np.zeros(len(t_grid))
    if len(t_grid):
        fresh[0] = float(idx[0] >= 0)
        fresh[1:] = (np.diff(idx) > 0).astype(float)
    return out, fresh


def n_rotors(vehicle: "Vehicle | None") -> int:
    return 4 if vehicle is None else vehicle.config.n_rotors


def build(path: Path, fmt: str, cols: dict[str, np.ndarray], n_rotors: int, notes: Notes,
          meta: dict, vehicle: "Vehicle | None" = None) -> Recording:
    """The Recording: blank (NaN) pwm columns where the file has none, t strictly increasing,
    columns in recording.md order, meta with the format, vehicle and notes."""
    t = np.asarray(cols.get("t", []), float)
    if t.size == 0:
        raise ReaderError(f"{path}: no samples")
    if not np.all(np.isfinite(t)):
        raise ReaderError(f"{path}: time has missing or non-finite values")
    if np.any(np.diff(t) <= 0):
        raise ReaderError(f"{path}: time is not strictly increasing")
    n = len(t)
    pwm = [f"pwm{i}" for i in range(1, n_rotors + 1)]
    for name in pwm:
        if name not in cols:
            cols[name] = np.full(n, np.nan)
    for k, v in cols.items():
        if len(v) != n:
            raise ReaderError(f"{path}: internal: column {k} has {len(v)} rows, t has {n}")
    order = ["t"] + pwm + [c for c in STANDARD_ORDER[1:] if c in cols]
    order += sorted(c for c in cols if c not in order)
    out = {k: np.asarray(cols[k], float) for k in order}
    m = {"source": fmt, "source_format": fmt, "file": path.name}
    if vehicle is not None:
        m["vehicle"] = vehicle.config.name
        m["command_unit"] = vehicle.config.command_unit
    m.update({k: str(v) for k, v in meta.items()})
    m["rows"] = str(n)
    m["notes"] = notes.list()
    return Recording(out, m)
