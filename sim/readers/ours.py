"""Our own recording CSV / CSV.gz (docs/spec/recording.md), parsed by `sim.recording.read_csv`."""
from __future__ import annotations

from pathlib import Path

from sim.readers.common import Limits, Notes, Reader, ReaderError, Vehicle
from sim.recording import RecordingError, read_csv

FORMAT = "ours"
VEHICLE = None           # any vehicle: the one --vehicle names


def detect_header(names: list[str]) -> bool:
    return "t" in names and "pwm1" in names


def notes_from_meta(meta: dict) -> list[str]:
    """The notes a converter wrote as `# note_1: ...` lines, in order."""
    keys = sorted((k for k in meta if k.startswith("note_") and k[5:].isdigit()), key=lambda k: int(k[5:]))
    return [meta[k] for k in keys]


def read(path: Path, vehicle: Vehicle | None = None, limits: Limits = Limits()):
    try:
        # plain or gzip told apart by content: the file's name does not matter
        rec = read_csv(path, limits.require, limits.max_rows, limits.max_bytes)
    except RecordingError as e:
        raise ReaderError(str(e)) from None
    notes = Notes()
    for n in notes_from_meta(rec.meta):
        notes.add(n)
    if vehicle is not None:
        n = sum(1 for k in rec.columns if k.startswith("pwm") and k[3:].isdigit())
        if n != vehicle.config.n_rotors:
            raise ReaderError(f"{path}: {n} pwm columns, but {vehicle.label} has {vehicle.config.n_rotors} rotors")
    rec.meta = {k: v for k, v in rec.meta.items() if not (k.startswith("note_") and k[5:].isdigit())}
    rec.meta.setdefault("source", FORMAT)
    rec.meta["source_format"] = rec.meta.get("source_format", FORMAT)
    rec.meta.setdefault("file", path.name)
    rec.meta["notes"] = notes.list()
    return rec


READER = Reader(FORMAT, "a recording (recording.md CSV)", read, lambda head: detect_header(head.names),
                suffixes=(".csv", ".csv.gz"), priority=90, vehicle=VEHICLE, limits=True,
                signature="header t, pwm1..")
