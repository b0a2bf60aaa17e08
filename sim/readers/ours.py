"""Our own recording CSV / CSV.gz (docs/spec/recording.md), read by `sim.recording.read_recording`."""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

from sim.readers.common import Notes, ReaderError, Vehicle
from sim.recording import RecordingError, read_recording

FORMAT = "ours"
VEHICLE = None           # any vehicle: the one --vehicle names


def detect_header(names: list[str]) -> bool:
    return "t" in names and "pwm1" in names


def notes_from_meta(meta: dict) -> list[str]:
    """The notes a converter wrote as `# note_1: ...` lines, in order."""
    keys = sorted((k for k in meta if k.startswith("note_") and k[5:].isdigit()), key=lambda k: int(k[5:]))
    return [meta[k] for k in keys]


def read(path: Path, vehicle: Vehicle | None = None):
    with open(path, "rb") as f:
        gz = f.read(2) == b"\x1f\x8b"
    try:
        if gz == (path.suffix == ".gz") and path.suffix not in (".mat", ".parquet"):
            rec = read_recording(path)
        else:
            # read_recording goes by the suffix; give it one that says what the bytes are
            with tempfile.TemporaryDirectory() as d:
                tmp = Path(d) / ("r.csv.gz" if gz else "r.csv")
                shutil.copyfile(path, tmp)
                try:
                    rec = read_recording(tmp)
                except RecordingError as e:
                    raise RecordingError(str(e).replace(str(tmp), str(path))) from None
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
