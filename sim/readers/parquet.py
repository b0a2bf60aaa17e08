"""Recordings stored as Parquet (recording.md: same columns as the CSV), through pyarrow.

The CSV's `# key: value` metadata is kept as the Parquet schema's key-value metadata (notes as
`note_1`, `note_2`, ... as in the CSV).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from sim.readers.common import Notes, Reader, ReaderError, Vehicle
from sim.readers.ours import notes_from_meta
from sim.recording import REQUIRED, Recording

FORMAT = "parquet"
VEHICLE = None           # any vehicle: the one --vehicle names
MAGIC = b"PAR1"


def detect(head: bytes) -> bool:
    return head[:4] == MAGIC


def flat_meta(meta: dict) -> dict[str, str]:
    """Metadata as the CSV header holds it: strings, the notes list as note_1..note_k."""
    out = {k: str(v) for k, v in meta.items() if k != "notes"}
    for i, n in enumerate(meta.get("notes") or [], start=1):
        out[f"note_{i}"] = str(n)
    return out


def write_parquet(path: str | Path, rec: Recording) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({k: pa.array(np.asarray(v, float)) for k, v in rec.columns.items()})
    table = table.replace_schema_metadata({k.encode(): v.encode() for k, v in flat_meta(rec.meta).items()})
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)
    return path


def read(path: Path, vehicle: Vehicle | None = None):
    try:
        import pyarrow.parquet as pq
    except ImportError:
        raise ReaderError(f"{path}: Parquet needs pyarrow, which this installation lacks") from None
    try:
        table = pq.read_table(path)
    except Exception as e:  # noqa: BLE001 - pyarrow raises several types for a bad file
        raise ReaderError(f"{path}: not a readable Parquet file: {str(e).splitlines()[0]}") from None
    cols = {}
    for name in table.column_names:
        try:
            cols[name] = np.asarray(table.column(name).to_numpy(zero_copy_only=False), float)
        except (TypeError, ValueError):
            raise ReaderError(f"{path}: column '{name}' is not numeric") from None
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items() if not k.startswith(b"pandas")}
    rec = Recording(cols, meta)
    missing = [c for c in REQUIRED if c not in rec]
    if missing:
        raise ReaderError(f"{path}: missing required column(s): {', '.join(missing)}")
    if len(rec) and np.any(np.diff(rec["t"]) <= 0):
        raise ReaderError(f"{path}: column 't' must be strictly increasing")
    notes = Notes()
    for n in notes_from_meta(meta):
        notes.add(n)
    rec.meta = {k: v for k, v in meta.items() if not (k.startswith("note_") and k[5:].isdigit())}
    rec.meta["source_format"] = FORMAT
    rec.meta.setdefault("file", path.name)
    rec.meta["notes"] = notes.list()
    return rec


READER = Reader(FORMAT, "a recording stored as Parquet", read, lambda head: detect(head.raw),
                suffixes=(".parquet",), priority=10, vehicle=VEHICLE, signature="magic PAR1")
