"""`qball diagnose --batch DIR_OR_GLOB --out DIR`: a whole archive of recordings diagnosed on a Dask cluster.

Every file of the folder (recursively; not our own JSON, HTML, YAML, Markdown or images) or of the glob
is one task: `qball diagnose`'s own path (backend/commands/diagnose.py `diagnose_file`), so any format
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

from backend.campaign.store import ResultStore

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
    from backend.cli import UserError
    from backend.campaign.flights import diagnosis_columns
    from backend.commands.diagnose import diagnose_file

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


def _changes(table):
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


def run_batch(args) -> int:
    import pyarrow as pa

    from backend.cli import UserError
    from backend.campaign.engine import ClusterError, dask_client, run_tasks
    from backend.commands.campaign import check_cluster_options
    from backend.commands.common import first_of

    check_cluster_options(args)
    if args.out is None:
        raise UserError("--batch needs --out DIR")
    for name in ("json", "report"):
        if getattr(args, name):
            raise UserError(f"--{name} belongs to 'qball diagnose RECORDING'; --batch writes DIR/reports/")
    if args.seed != "0" or args.cases is not None:
        raise UserError("--seed and --cases belong to 'qball diagnose generate'")
    files, root = find_recordings(args.batch, Path(args.out))
    if not files:
        raise UserError(f"--batch {args.batch}: no files")
    from sim.config import ConfigError
    from sim.diagnosis.pipeline import load_vehicle_config

    try:
        load_vehicle_config(args.vehicle)        # a bad vehicle is one error, not one per file
    except ConfigError as e:
        raise UserError(first_of(e)) from None
    out = Path(args.out)
    reports = out / "reports"
    reports.mkdir(parents=True, exist_ok=True)
    store = ResultStore(out, "summary.parquet")
    todo_all = items(files, root, args.vehicle, args.baseline)
    done = store.done_ids()
    todo = [i for i in todo_all if i["flight_id"] not in done]

    def write(rows):
        for r in rows:
            text, html = r.pop("_json", None), r.pop("_html", None)
            if text is not None:
                (reports / f"{r['name']}.json").write_text(text)
            if html is not None:
                (reports / f"{r['name']}.html").write_text(html)
        store.write(rows)

    failed = []
    if todo:
        if not args.quiet:
            print(f"diagnose --batch: {len(todo_all)} files, {len(todo_all) - len(todo)} done before, "
                  f"diagnosing {len(todo)}", file=sys.stderr, flush=True)
        try:
            with dask_client(args.scheduler, args.workers) as client:
                failed = run_tasks(client, diagnose_items, [[i] for i in todo], (args.vehicle, list(args.baseline)),
                                   write, len(todo), "diagnose", args.quiet)
        except ClusterError as e:
            raise UserError(str(e)) from None
    table, _ = store.gather([i["flight_id"] for i in todo_all])
    if "recorded_utc" in table.column_names:
        table = table.sort_by([("recorded_utc", "ascending")])
    table = table.append_column("change_since_previous", pa.array(_changes(table), pa.string()))
    store.save(table)
    print_summary(table)
    bad = sum(1 for e in table.column("error").to_pylist() if e) if "error" in table.column_names else 0
    print(f"{table.num_rows} files: reports in {reports}, table {store.table_path}"
          + (f"; {bad} could not be diagnosed (their error is in the table)" if bad else "")
          + (f"; {sum(len(b) for b, _ in failed)} not run by the cluster (re-run to retry)" if failed else ""))
    return 1 if failed else 0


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
