"""Flight logs of any supported kind as a Recording (docs/spec/recording.md columns): the one door.

    rec = read_recording("E8_log00", vehicle="configs/vehicle/crazyflie21.yaml")

Every reader is a module of this package that declares `READER` (sim/readers/common.py `Reader`):
its format name, suffixes, content sniffing (on the bounded `Head` of the file), detection
priority and the vehicle its logs imply.  The registry below discovers them by import, as
sim/effects/ does effects, so a new format is one module and its test (docs/extending/reader.md).

The format is chosen from the file's content (magic bytes, else the CSV header line), never from
its name; `format=` forces one.  Motor numbering comes from the vehicle file's
`rotors[i].log_name`; a reader that needs it and does not find it raises `ReaderError` naming the
field.  `rec.meta["notes"]` lists, once each, what the file lacks and how it was mapped.
"""
from __future__ import annotations

import zlib
from pathlib import Path

from sim.readers.common import HEAD_BYTES, Head, Limits, Reader, ReaderError, Vehicle
from sim.recording import MAX_ROWS, MAX_TEXT_BYTES, Recording
from sim.registry import discover as discover_entries

_NOT_READERS = {"common", "usdlog_format"}     # shared helpers of the readers, not formats


def discover(package: str = __name__, path=None) -> dict[str, Reader]:
    """Every `READER` of the modules in `package`, in sniffing order (priority, then name)."""
    return discover_entries(package, path if path is not None else __path__, "READER", Reader, _NOT_READERS,
                            order=lambda r: (r.priority, r.name))


FORMATS: dict[str, Reader] = discover()

__all__ = ["FORMATS", "Reader", "ReaderError", "detect_format", "discover", "format_vehicle", "read_recording",
           "register"]


def register(reader: Reader) -> None:
    """Add a reader defined outside this package (a plug-in, a test); it is sniffed in priority order."""
    if not isinstance(reader, Reader):
        raise TypeError(f"not a Reader: {reader!r}")
    FORMATS[reader.name] = reader
    ordered = sorted(FORMATS.values(), key=lambda r: (r.priority, r.name))
    FORMATS.clear()
    FORMATS.update((r.name, r) for r in ordered)


def unregister(name: str) -> None:
    FORMATS.pop(name, None)


def _tried() -> str:
    def one(r: Reader) -> str:
        said = "; ".join(x for x in (" ".join(r.suffixes), r.signature) if x)
        return f"{r.name} ({said})" if said else r.name
    return ", ".join(one(r) for r in FORMATS.values())


def detect_format(path: str | Path) -> str:
    """The format name of a file, from its first bytes (a gzip file's decompressed start for text formats)."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(HEAD_BYTES)
    except IsADirectoryError:
        raise ReaderError(f"{path}: a directory, not a log file") from None
    except OSError as e:
        raise ReaderError(f"{path}: cannot read: {e.strerror or e}") from None
    if not raw:
        raise ReaderError(f"{path}: empty file")
    head = Head(path, raw)
    why = None
    for r in FORMATS.values():
        try:
            if r.sniff(head):
                return r.name
        except ReaderError as e:          # the start is not text, or has no header: says why if nothing claims it
            why = why or str(e)
    if why is None:
        names = head.names
        why = (f"{path}: a CSV whose header ({', '.join(names[:6])}{', ...' if len(names) > 6 else ''}) "
               f"is not one a reader knows")
    raise ReaderError(f"{why}; formats tried: {_tried()}")


def format_vehicle(path: str | Path) -> tuple[Path, str] | None:
    """(vehicle file, why) when the file's format is written by one vehicle only (a Crazyflie's logs), else None.

    For commands given no --vehicle: the vehicle is then taken from the format, and the command says so.
    """
    from sim.config import CONFIG_DIR
    fmt = FORMATS[detect_format(path)]
    if fmt.vehicle is None:
        return None
    return CONFIG_DIR / "vehicle" / fmt.vehicle, f"{fmt.what}: no --vehicle given, using configs/vehicle/{fmt.vehicle}"


def _vehicle(vehicle) -> Vehicle | None:
    if vehicle is None or isinstance(vehicle, Vehicle):
        return vehicle
    if isinstance(vehicle, (str, Path)):
        from sim.config import load_vehicle
        return Vehicle(load_vehicle(vehicle), f"vehicle file {Path(vehicle).name}")
    return Vehicle(vehicle)


def read_recording(path: str | Path, vehicle=None, format: str | None = None, *, require: list[str] | None = None,
                   max_rows: int = MAX_ROWS, max_bytes: int = MAX_TEXT_BYTES) -> Recording:
    """Read a flight log of any supported format as a Recording: the one door every caller uses.

    Parameters
    ----------
    path : the file.
    vehicle : a VehicleConfig, a vehicle YAML path, or None (enough for our own formats; logs with motor
        commands need the vehicle file's rotor log names).
    format : force a reader by name (default: detected from the content).
    require : columns that must be present (default: recording.md's t, pwm1..pwm4; our CSV only).
    max_rows, max_bytes : budgets; a streaming reader enforces them as it reads, for the others the file
        size and the row count are checked.

    Raises
    ------
    ReaderError (a RecordingError) : one line naming the file and the reason.
    """
    path = Path(path)
    if not path.exists():
        raise ReaderError(f"{path}: no such file")
    if format is None:
        format = detect_format(path)
    elif format not in FORMATS:
        raise ReaderError(f"--format {format!r}: unknown; known: {', '.join(FORMATS)}")
    reader = FORMATS[format]
    veh = _vehicle(vehicle)         # a bad vehicle file is its own ConfigError, raised before the log is read
    try:
        if reader.limits:
            rec = reader.read(path, veh, Limits(max_rows, max_bytes, require))
        else:
            size = path.stat().st_size
            if size > max_bytes:
                raise ReaderError(f"{path}: {size} bytes; at most {max_bytes}")
            rec = reader.read(path, veh)
            if len(rec) > max_rows:
                raise ReaderError(f"{path}: more than {max_rows} rows; split the recording")
    except ReaderError:
        raise
    except MemoryError:
        raise ReaderError(f"{path}: too large to read as {format}") from None
    except (ValueError, KeyError, IndexError, OSError, EOFError, zlib.error) as e:
        # a malformed file past what the reader checks: one line, not a traceback
        raise ReaderError(f"{path}: not a readable {format} file ({type(e).__name__}: "
                          f"{str(e).splitlines()[0] if str(e) else ''})") from None
    return rec
