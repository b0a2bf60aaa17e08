"""A whole archive of recordings diagnosed on a Dask cluster (what `qball diagnose --batch DIR_OR_GLOB --out DIR` runs).

Every file of the folder (recursively; not our own JSON, HTML, YAML, Markdown or images) or of the glob
is one task: `qball diagnose`'s own path (backend/diagnose_service.py `diagnose_file`), so any format
it reads is read here.  The driver writes DIR/reports/NAME.json and NAME.html as each finishes, then its
row (DIR/parts/, as a campaign's); a file that cannot be diagnosed is a row with its one-line error.
The id of a file is the hash of its contents and of the nominal vehicle (and the baseline flights): a
re-run skips what is done, an edited file is diagnosed again.

DIR/summary.parquet has one row per file in time order (the log's own start time where it has one, else
the file's modification time): vehicle, verdict, the effects found, and what changed since the same
vehicle's previous flight in the archive (effects new and gone).
"""
from __future__ import annotations

import glob
import hashlib
import json
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

from backend.campaign.results import ResultStore

NOT_LOGS = {".json", ".html", ".htm", ".md", ".txt", ".yaml", ".yml", ".png", ".jpg", ".svg", ".py"}
HASH_CHUNK = 1 << 20


def find_recordings(spec: str, out: Path | None = None) -> tuple[list[Path], Path]:
    """(the files to diagnose, sorted; the folder their report names are relative to); nothing under `out`."""
    p = Path(spec)
    if p.is_dir():
        files = [f for f in p.rglob("*") if f.is_file() and f.suffix.lower() not in NOT_LOGS
                 and not any(part.startswith(".") for part in f.relative_to(p).parts)]
        root = p
    else:
        files = [Path(f) for f in glob.glob(spec, recursive=True) if Path(f).is_file()]
        root = Path(_common_parent(files)) if files else Path(".")
    if out is not None:       # the batch's own output inside the archive (its parts are Parquet, a log format)
        files = [f for f in files if not f.resolve().is_relative_to(out.resolve())]
    return sorted(files), root


def _common_parent(files: list[Path]) -> str:
    import os

    return os.path.commonpath([str(f.resolve().parent) for f in files])


def _file_digest(path: Path) -> str:
    h = hashlib.sha1()
    with open(path, "rb") as f:
        while chunk := f.read(HASH_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def report_name(path: Path, root: Path) -> str:
    """A file's report name: its path under the root with '/' as '__' (unique within the archive)."""
    try:
        rel = path.resolve().relative_to(root.resolve())
    except ValueError:
        rel = Path(path.name)
    return "__".join(rel.parts)


def items(files: list[Path], root: Path, vehicle: str | None, baseline: list[str]) -> list[dict]:
    context = [_file_digest(Path(vehicle)) if vehicle else "default"] + [_file_digest(Path(b)) for b in baseline]
    out = []
    for f in files:
        try:
            digest = _file_digest(f)
        except OSError as e:
            digest = f"unreadable:{f}:{e.strerror}"
        fid = hashlib.sha1("\n".join([digest, *context]).encode()).hexdigest()[:16]
        out.append({"flight_id": fid, "file": str(f), "name": report_name(f, root)})
    return out


def _recorded_utc(meta: dict, path: Path) -> str:
    t = meta.get("start_time_utc")
    if t:
        return str(t)
    return datetime.fromtimestamp(path.stat().st_mtime, timezone.utc).isoformat()


def diagnose_items(batch: list[dict], vehicle: str | None, baseline: list[str]) -> list[dict]:
    """Worker task: diagnose each file; its row, with the JSON and HTML texts for the driver to write."""
    from backend.campaign.flights import diagnosis_columns
    from backend.diagnose_service import diagnose_file
    from backend.errors import UserError

    rows = []
    for item in batch:
        path = Path(item["file"])
        row = dict(item)
        t0 = time.perf_counter()
        notes = []
        try:
            result, html, meta = diagnose_file(path, vehicle, baseline, report=True, on_note=notes.append)
        except UserError as e:
            row.update(error=str(e), recorded_utc=_recorded_utc({}, path) if path.exists() else None)
        else:
            row.update(recorded_utc=_recorded_utc(meta, path), format=meta.get("source_format"),
                       vehicle=(result.get("data") or {}).get("vehicle") or meta.get("vehicle"),
                       duration_s=(result.get("data") or {}).get("duration_s"), note="; ".join(notes) or None)
            row.update(diagnosis_columns(result))
            row["_json"] = json.dumps(result, indent=2)
            row["_html"] = html
        row["wall_s"] = time.perf_counter() - t0
        rows.append(row)
    return rows


def changes_since_previous(table):
    """Per row: the effects found that the same vehicle's previous flight (in time order) did not have, and back."""
    cols = table.to_pydict()
    last: dict = {}
    out = []
    for veh, found, err in zip(cols.get("vehicle", [None] * table.num_rows), cols.get("diag_findings", []),
                               cols.get("error", [None] * table.num_rows)):
        if err or found is None:
            out.append(None)
            continue
        now, before = set(found), last.get(veh)
        last[veh] = now
        if before is None:
            out.append("first flight" + (f": {', '.join(sorted(now))}" if now else ": clean"))
        else:
            parts = [f"new {', '.join(sorted(now - before))}" if now - before else "",
                     f"gone {', '.join(sorted(before - now))}" if before - now else ""]
            out.append("; ".join(p for p in parts if p) or "unchanged")
    return out


def print_summary(table) -> None:
    cols = table.to_pydict()
    n = table.num_rows
    for i in range(n):
        get = lambda k: (cols.get(k) or [None] * n)[i]   # noqa: E731
        when = (get("recorded_utc") or "")[:19]
        if get("error"):
            print(f"{when:19}  {get('name')}: error: {get('error')}")
            continue
        found = ", ".join(get("diag_findings") or []) or "-"
        print(f"{when:19}  {get('name')}  {get('vehicle')}  {get('diag_verdict')}: {found}  "
              f"({get('change_since_previous')})")
