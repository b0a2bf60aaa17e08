"""Flight logs of any supported kind as a Recording (docs/spec/recording.md columns).

    rec = read_any("E8_log00", vehicle="configs/vehicle/crazyflie21.yaml")

The format is chosen from the file's content (magic bytes, else the CSV header line), never
from its name; `format=` forces one.  Motor numbering comes from the vehicle file's
`rotors[i].log_name`; a reader that needs it and does not find it raises `ReaderError` naming
the field.  `rec.meta["notes"]` lists, once each, what the file lacks and how it was mapped.

Formats: ours (CSV / CSV.gz), parquet, thesis_mat, crazyflie_usdlog, nanobench_csv, px4_ulog.
"""
from __future__ import annotations

import zlib
from pathlib import Path

from sim.readers import crazyflie_usdlog, nanobench_csv, ours, parquet, px4_ulog, thesis_mat
from sim.readers.common import ReaderError, Vehicle
from sim.recording import Recording

FORMATS = {m.FORMAT: m for m in (ours, parquet, thesis_mat, crazyflie_usdlog, nanobench_csv, px4_ulog)}
_HEAD_BYTES = 4096
_GZ_HEAD_BYTES = 1 << 16

__all__ = ["FORMATS", "ReaderError", "detect_format", "format_vehicle", "read_any"]


def _header_names(text: str) -> list[str] | None:
    """The column names of a CSV text's header (after `#` metadata lines), or None."""
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith("#") or not line.strip():
            continue
        # a header line cut by the sample size is not a header we can judge
        if i == len(lines) - 1 and not text.endswith("\n"):
            return None
        return [n.strip() for n in line.split(",")]
    return None


def detect_format(path: str | Path) -> str:
    """The format name of a file, from its first bytes (and its decompressed start for gzip)."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(_HEAD_BYTES)
    except IsADirectoryError:
        raise ReaderError(f"{path}: a directory, not a log file") from None
    except OSError as e:
        raise ReaderError(f"{path}: cannot read: {e.strerror or e}") from None
    if not head:
        raise ReaderError(f"{path}: empty file")
    for name in ("parquet", "thesis_mat", "crazyflie_usdlog", "px4_ulog"):
        if FORMATS[name].detect(head):
            return name
    text_head = head
    if head[:2] == b"\x1f\x8b":
        # a decompressor, not gzip.open: a stream cut short still shows its header line
        try:
            with open(path, "rb") as f:
                text_head = zlib.decompressobj(16 + zlib.MAX_WBITS).decompress(f.read(_GZ_HEAD_BYTES), _GZ_HEAD_BYTES)
        except zlib.error as e:
            raise ReaderError(f"{path}: a gzip file that cannot be decompressed: {e}") from None
    try:
        text = text_head.decode("utf-8")
    except UnicodeDecodeError as e:
        if e.start < len(text_head) - 4:         # not just a multi-byte character cut by the sample
            raise ReaderError(f"{path}: not a log format we read (binary, no known magic bytes)") from None
        text = text_head[:e.start].decode("utf-8")
    names = _header_names(text)
    if names is None:
        where = " after decompression" if text_head is not head else ""
        raise ReaderError(f"{path}: no complete CSV header line in its first {len(text_head)} bytes{where}")
    if nanobench_csv.detect_header(names):
        return "nanobench_csv"
    if ours.detect_header(names):
        return "ours"
    raise ReaderError(f"{path}: a CSV whose header ({', '.join(names[:6])}{', ...' if len(names) > 6 else ''}) "
                      f"is neither a recording (t, pwm1..) nor a NanoBench log (t, px.., qx.., motor_motor_..)")


def format_vehicle(path: str | Path) -> tuple[Path, str] | None:
    """(vehicle file, why) when the file's format is written by one vehicle only (a Crazyflie's logs), else None.

    For commands given no --vehicle: the vehicle is then taken from the format, and the command says so.
    """
    from sim.config import CONFIG_DIR
    fmt = FORMATS[detect_format(path)]
    if fmt.VEHICLE is None:
        return None
    return CONFIG_DIR / "vehicle" / fmt.VEHICLE, f"{fmt.WHAT}: no --vehicle given, using configs/vehicle/{fmt.VEHICLE}"


def _vehicle(vehicle) -> Vehicle | None:
    if vehicle is None or isinstance(vehicle, Vehicle):
        return vehicle
    if isinstance(vehicle, (str, Path)):
        from sim.config import load_vehicle
        return Vehicle(load_vehicle(vehicle), f"vehicle file {Path(vehicle).name}")
    return Vehicle(vehicle)


def read_any(path: str | Path, vehicle=None, format: str | None = None) -> Recording:
    """Read a flight log of any supported format as a Recording.

    vehicle: a VehicleConfig, a vehicle YAML path, or None (enough for our own formats; logs with
    motor commands need the vehicle file's rotor log names).  format: force a reader by name.
    """
    path = Path(path)
    if not path.exists():
        raise ReaderError(f"{path}: no such file")
    if format is None:
        format = detect_format(path)
    elif format not in FORMATS:
        raise ReaderError(f"--format {format!r}: unknown; known: {', '.join(FORMATS)}")
    veh = _vehicle(vehicle)         # a bad vehicle file is its own ConfigError, raised before the log is read
    try:
        return FORMATS[format].read(path, veh)
    except ReaderError:
        raise
    except MemoryError:
        raise ReaderError(f"{path}: too large to read as {format}") from None
    except (ValueError, KeyError, IndexError, OSError, EOFError, zlib.error) as e:
        # a malformed file past what the reader checks: one line, not a traceback
        raise ReaderError(f"{path}: not a readable {format} file ({type(e).__name__}: "
                          f"{str(e).splitlines()[0] if str(e) else ''})") from None
