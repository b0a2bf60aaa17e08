"""`qball convert`: any supported flight log as a recording.md CSV.

    qball convert IN --out OUT.csv [--vehicle FILE] [--format NAME]

IN's format is found from its content (ours, parquet, thesis_mat, crazyflie_usdlog,
nanobench_csv, px4_ulog); --format forces one.  Logs with motor commands need --vehicle: its
rotors' `log_name` say which log column drives which rotor.  OUT ending in .parquet writes
Parquet, .csv.gz gzip-compressed CSV.  Prints one summary line: format, rows, duration, the
columns present and the notes (what the file lacks, how it was mapped).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from backend.errors import first_of
from backend.recording_input import vehicle_of_format


def register(subparsers) -> None:
    p = subparsers.add_parser("convert", help="convert a flight log (Crazyflie, NanoBench, PX4, .mat, ...) "
                              "to a recording CSV", description=__doc__,
                              formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("input", metavar="IN", type=Path, help="the log file")
    p.add_argument("--out", required=True, type=Path, metavar="OUT.csv", help="the recording to write")
    p.add_argument("--vehicle", type=Path, default=None, metavar="FILE",
                   help="vehicle file mapping motors, units and frames (e.g. configs/vehicle/crazyflie21.yaml)")
    p.add_argument("--format", default=None, metavar="NAME", help="force the reader (default: from the content)")
    p.set_defaults(func=run)


def run(args) -> int:
    import numpy as np

    from backend.errors import UserError
    from sim.config import ConfigError
    from sim.readers import FORMATS, read_recording
    from sim.readers.parquet import flat_meta, write_parquet
    from sim.recording import Recording, RecordingError, write_recording

    if args.format is not None and args.format not in FORMATS:
        raise UserError(f"--format {args.format!r}: unknown; known: {', '.join(FORMATS)}")
    from_format = vehicle_of_format(Path(args.input)) if args.vehicle is None and args.format is None else None
    vehicle = from_format[0] if from_format else args.vehicle
    try:
        rec = read_recording(args.input, vehicle=vehicle, format=args.format)
    except ConfigError as e:
        raise UserError(first_of(e)) from None
    except (RecordingError, OSError) as e:
        raise UserError(str(e).splitlines()[0]) from None
    if from_format:       # said once the file has read (a bad file's error stays one line)
        print(f"{args.input}: {from_format[1]}", file=sys.stderr)
    notes = list(rec.meta.get("notes") or [])
    out = Recording(rec.columns, flat_meta(rec.meta))
    try:
        if args.out.suffix == ".parquet":
            write_parquet(args.out, out)
        else:
            write_recording(args.out, out)
    except OSError as e:
        raise UserError(f"{args.out}: cannot write: {e.strerror or e}") from None
    t = rec["t"]
    present = [k for k, v in rec.columns.items() if np.isfinite(v).any()]
    blank = [k for k in rec.columns if k not in present]
    print(f"{args.input}: {rec.meta.get('source_format')}, {len(rec)} rows, {t[-1] - t[0]:.2f} s; "
          f"columns: {', '.join(present)}" + (f"; blank: {', '.join(blank)}" if blank else "")
          + (f"; notes: {'; '.join(notes)}" if notes else "") + f" -> {args.out}")
    return 0
