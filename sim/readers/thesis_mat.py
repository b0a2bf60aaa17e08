"""The thesis' Qball .mat logs (`qball_data`), read by `sim.matimport` (rows from configs/import/)."""
from __future__ import annotations

from pathlib import Path

from sim.matimport import import_thesis_mat
from sim.readers.common import Notes, Reader, ReaderError, Vehicle
from sim.recording import RecordingError

FORMAT = "thesis_mat"
VEHICLE = None           # any vehicle: the one --vehicle names


def detect(head: bytes) -> bool:
    return head.startswith(b"MATLAB 5.0 MAT-file") or head.startswith(b"MATLAB 7.3 MAT-file")


def read(path: Path, vehicle: Vehicle | None = None):
    if path.read_bytes()[:19] == b"MATLAB 7.3 MAT-file":
        raise ReaderError(f"{path}: a MATLAB v7.3 (HDF5) file; save it with -v7 to read it")
    if vehicle is not None and vehicle.config.name != "qball_x4":
        raise ReaderError(f"{path}: a thesis .mat is a Qball-X4 flight, not {vehicle.label}")
    try:
        rec = import_thesis_mat(path)
    except RecordingError as e:
        raise ReaderError(str(e)) from None
    notes = Notes()
    notes.add("Qball-X4 thesis log: Optitrack mapped to W by configs/import/thesis_mat.yaml; trimmed from "
              "throttle-up to touch-down")
    rec.meta.update({"source_format": FORMAT, "vehicle": "qball_x4", "notes": notes.list()})
    return rec


READER = Reader(FORMAT, "a thesis Qball-X4 .mat log", read, lambda head: detect(head.raw),
                suffixes=(".mat",), priority=10, vehicle=VEHICLE, signature="MATLAB MAT-file header")
