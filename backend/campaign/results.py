"""Results written in parts as they finish, then gathered into one Parquet table (pyarrow).

Every finished task's rows go to `DIR/parts/<hash>.parquet` at once (written to a temporary name, then
renamed: a killed run leaves whole parts only), so a killed campaign loses at most the flights in
progress.  `done_ids` reads the ids back; a re-run flies only the others.  `gather` gives the table of
the current campaign's flights in campaign order, `save` writes it; parts of flights no longer in the
campaign stay in `parts/` and are left out of the table.
"""
from __future__ import annotations

import hashlib
import math
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

ID = "flight_id"
LIST_COLUMNS = ("diag_findings", "diag_outside_vocabulary", "diag_untestable")


def _finite(v):
    return None if isinstance(v, float) and not math.isfinite(v) else v


def to_table(rows: list[dict]) -> pa.Table:
    """Rows (dicts with possibly different keys) as one table; a missing or non-finite value is null."""
    names: dict[str, None] = {}
    for r in rows:
        names.update(dict.fromkeys(r))
    cols = {}
    for k in names:
        vals = [_finite(r.get(k)) for r in rows]
        cols[k] = pa.array(vals, type=pa.list_(pa.string())) if k in LIST_COLUMNS else pa.array(vals)
    return pa.table(cols)


def write_atomic(table: pa.Table, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


class ResultStore:
    def __init__(self, out: str | Path, table_name: str = "results.parquet"):
        self.out = Path(out)
        self.parts = self.out / "parts"
        self.table_path = self.out / table_name
        self.parts.mkdir(parents=True, exist_ok=True)

    def _part_files(self) -> list[Path]:
        return sorted(self.parts.glob("*.parquet"))

    def done_ids(self) -> set[str]:
        done: set[str] = set()
        for f in self._part_files():
            try:
                done.update(pq.read_table(f, columns=[ID]).column(ID).to_pylist())
            except (OSError, pa.ArrowException, KeyError):
                continue        # not one of ours or unreadable: its flights are flown again
        return done

    def write(self, rows: list[dict]) -> Path:
        key = hashlib.sha1("\n".join(r[ID] for r in rows).encode()).hexdigest()[:20]
        path = self.parts / f"{key}.parquet"
        write_atomic(to_table(rows), path)
        return path

    def gather(self, order: list[str]) -> tuple[pa.Table, int]:
        """(the table of the flights in `order`, in that order; how many other rows the parts hold)."""
        tables = []
        for f in self._part_files():
            try:
                tables.append(pq.read_table(f))
            except (OSError, pa.ArrowException):
                continue
        if not tables:
            return pa.table({ID: pa.array([], pa.string())}), 0
        table = pa.concat_tables(tables, promote_options="permissive")
        ids = table.column(ID).to_pylist()
        first = {}
        for i, fid in enumerate(ids):
            first.setdefault(fid, i)        # a flight in two parts (a re-run raced a kill): its first row
        rank = {fid: k for k, fid in enumerate(order)}
        keep = sorted((i for fid, i in first.items() if fid in rank), key=lambda i: rank[ids[i]])
        return table.take(pa.array(keep, pa.int64())), len(first) - len(keep)

    @staticmethod
    def with_inputs(table: pa.Table, flights: list[dict]) -> pa.Table:
        """The table with its input columns taken from the campaign's flights (by id): the inputs are what
        the id was hashed from, so a part's own copy can only differ by a bug of the version that wrote it."""
        by_id = {f[ID]: f for f in flights}
        rows = [by_id[i] for i in table.column(ID).to_pylist()]
        inputs = to_table(rows) if rows else None
        for name in (inputs.column_names if inputs is not None else []):
            col = inputs.column(name)
            if name in table.column_names:
                table = table.set_column(table.column_names.index(name), name, col)
            else:
                table = table.append_column(name, col)
        return table

    def save(self, table: pa.Table) -> Path:
        write_atomic(table, self.table_path)
        return self.table_path
