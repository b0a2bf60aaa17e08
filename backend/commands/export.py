"""`qball export RECORDING --mcap OUT.mcap [--rate HZ]`: a recording as MCAP, which Foxglove opens.

Pose (motion capture, and the simulator's truth when present), a world -> qball
transform, commands, PWM and battery as typed JSON messages (JSON Schema);
see backend/formats/mcap_export.py for the topics.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from backend.errors import UserError


def register(sub) -> None:
    p = sub.add_parser("export", help="export a recording as MCAP (Foxglove)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording", type=Path, help="a recording (.csv, .csv.gz or a thesis .mat)")
    p.add_argument("--mcap", required=True, type=Path, metavar="OUT.mcap", help="the MCAP file to write")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="decimate to at most this rate (default: every sample)")
    p.set_defaults(func=run)


def run(args) -> int:
    from backend.formats.mcap_export import export_mcap
    from sim.recording import RecordingError
    from sim.readers import read_recording

    if args.rate is not None and not args.rate > 0:
        raise UserError(f"--rate must be > 0 (got {args.rate})")
    try:
        rec = read_recording(args.recording)
    except RecordingError as e:
        raise UserError(str(e)) from None
    try:
        counts = export_mcap(rec, args.mcap, args.rate)
    except OSError as e:
        raise UserError(f"{args.mcap}: cannot write: {e.strerror or e}") from None
    print(f"wrote {args.mcap}: " + ", ".join(f"{k} {n}" for k, n in counts.items()))
    return 0
