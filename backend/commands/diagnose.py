"""`qball diagnose`: find the physics a recording has and the nominal model lacks (docs/spec/diagnosis.md).

    qball diagnose RECORDING [--vehicle CONFIG] [--json OUT.json] [--report OUT.html]
    qball diagnose generate --out DIR [--seed N] [--cases NAME,...]
    qball diagnose --batch DIR_OR_GLOB --out DIR [--vehicle CONFIG] [--scheduler tcp://HOST:8786 | --workers N]

RECORDING is a flight recording (CSV, CSV.gz or a thesis .mat).  The recorded
PWM is the input and the measured motion the output; the controller that flew
is not needed.  Without --json the JSON goes to stdout.  Progress goes to
stderr.  Exit 0 whether or not a mismatch is found; 2 with a one-line message
on a file that cannot be used.

`generate` writes the proof set: closed-loop flights in the simulator with a
hidden effect the closed loop conceals (one CSV each, no `true_` columns) and
manifest.json with the true effects.

`--batch` diagnoses a whole archive (every file of a folder, recursively, or of a glob; any format
RECORDING may be) on a Dask cluster (backend/campaign/archive.py): one JSON and report each, a summary
table across them in time order, a bad file a row with its error; re-running resumes.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "diagnose", help="locate and explain sim-vs-real mismatches in a recording",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording", metavar="RECORDING", nargs="?", default=None,
                   help="recording file, or 'generate' to write the proof set")
    p.add_argument("--batch", default=None, metavar="DIR_OR_GLOB",
                   help="diagnose every recording in a folder (recursively) or matching a glob, on a Dask cluster: "
                        "DIR/reports/NAME.json and .html each, DIR/summary.parquet across them (resumable)")
    p.add_argument("--vehicle", default=None, metavar="CONFIG",
                   help="nominal vehicle: a sim config or a vehicle YAML (default: the vehicle of a Crazyflie "
                        "log's format, else configs/sim/default.yaml)")
    p.add_argument("--baseline", nargs="+", default=[], metavar="GOOD",
                   help="the same vehicle's known-good flights: also compare this flight's hover trim (rotor "
                        "commands of steady hover) with theirs (sim/diagnosis/trim.py; needs no IMU)")
    p.add_argument("--json", default=None, metavar="OUT.json", help="write the diagnosis JSON here")
    p.add_argument("--report", default=None, metavar="OUT.html", help="write the HTML report here")
    p.add_argument("--out", default=None, metavar="DIR", help="generate: folder for the proof set; --batch: output folder")
    p.add_argument("--seed", default="0", metavar="N", help="generate: base seed (default 0)")
    p.add_argument("--cases", default=None, metavar="LIST", help="generate: only these case names (comma separated)")
    p.add_argument("--no-discovery", action="store_true",
                   help="skip the discovery stage (terms, transients and sensor lags outside the vocabulary)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    from backend.commands.campaign import add_cluster_options

    add_cluster_options(p)
    p.set_defaults(func=run)


def check_not_batch(args) -> None:
    from backend.cli import UserError

    if args.scheduler is not None or args.workers is not None:
        raise UserError("--scheduler and --workers belong to --batch")


class _Progress:
    """One self-overwriting progress line on stderr; `close` ends it (also when the run fails)."""

    def __init__(self, quiet: bool, label: str):
        self.quiet, self.label, self.last, self.open = quiet, label, -1, False

    def __call__(self, frac: float, msg: str) -> None:
        if self.quiet or frac <= 0.0:
            return      # nothing until the recording has been checked: a refused file gives just its error line
        pct = int(round(100 * max(0.0, min(1.0, frac))))
        if pct != self.last:
            self.last = pct
            print(f"\r[{self.label}] {pct:3d} %  {msg[:60]:<60}", end="", file=sys.stderr, flush=True)
            self.open = True

    def close(self) -> None:
        if self.open:
            print(file=sys.stderr, flush=True)
            self.open = False


def _generate(args) -> int:
    from backend.cli import UserError
    from sim.diagnosis.generate import write_proof_set

    if args.out is None:
        raise UserError("generate needs --out DIR")
    try:
        seed = int(args.seed)
    except ValueError:
        raise UserError(f"--seed must be an integer, got {args.seed!r}") from None
    if seed < 0:
        raise UserError(f"--seed must be >= 0, got {seed}")
    for name in ("json", "report", "vehicle"):
        if getattr(args, name):
            raise UserError(f"--{name} belongs to 'qball diagnose RECORDING', not to generate")
    names = None
    if args.cases:
        from sim.diagnosis.generate import case_names

        names = [n.strip() for n in args.cases.split(",") if n.strip()]
        unknown = [n for n in names if n not in case_names()]
        if unknown:
            raise UserError(f"unknown case(s) {', '.join(unknown)}; known: {', '.join(case_names())}")
    show = _Progress(args.quiet, "generate")
    try:
        manifest = write_proof_set(args.out, seed, progress=show, names=names)
    finally:
        show.close()
    print(f"wrote {len(manifest['cases'])} recordings and manifest.json to {args.out}")
    return 0


def diagnose_file(path: Path, vehicle: str | None = None, baseline: list[str] = (), report: bool = False,
                  progress=None, on_note=None, discovery: bool = True) -> tuple[dict, str | None, dict]:
    """Diagnose one recording file as `qball diagnose` does: (result JSON, HTML report or None, its meta).

    Any problem with the file, the vehicle or the fit is a UserError of one line naming the file
    (also what `qball diagnose --batch` records in its table for a bad file).
    """
    from backend.cli import UserError
    from backend.commands.common import first_of
    from backend.recording_input import read_for_diagnosis
    from sim.config import ConfigError
    from sim.recording import RecordingError

    path = Path(path)
    try:
        from sim.diagnosis import DiagnosisError, diagnose, render_report
        from sim.diagnosis.pipeline import load_vehicle_config

        from backend.commands.common import vehicle_of_format

        from_format = vehicle_of_format(path) if vehicle is None else None
        if from_format:
            vehicle = from_format[0]
        cfg = load_vehicle_config(vehicle)
        rec, note = read_for_diagnosis(path, cfg.vehicle, str(path))
        if from_format and on_note:       # said once the file has read (a bad file's error stays one line)
            on_note(f"{path}: {from_format[1]}")
        if note and on_note:
            on_note(f"{path}: {note}")
        trim = _trim(rec, path, cfg, list(baseline)) if baseline else None
        try:
            from sim.diagnosis.settings import load_settings, without_discovery
            st = load_settings() if discovery else without_discovery(load_settings())
            result = diagnose(rec.without_truth(), cfg, progress=progress, name=path.name, settings=st)
        except DiagnosisError as e:
            if trim is None:
                import numpy as np
                has_pwm = "pwm1" in rec and np.isfinite(np.asarray(rec["pwm1"], float)).any()
                if has_pwm:      # what this log can still show: the commands of steady hover
                    raise DiagnosisError(f"{str(e).splitlines()[0]}; its motor commands can still be compared with "
                                         f"the same vehicle's good flights: add --baseline GOOD...") from None
                raise
            # no motion data to fit the model to (e.g. no IMU, no pitch): the trim is what can be said
            result = {"recording": path.name, "findings": [], "verdict": "trim only",
                      "selection": {"untestable": {"model fit": str(e).splitlines()[0]}}}
        if trim is not None:
            result["hover_trim"] = trim
        if from_format:
            result["vehicle_file"] = str(from_format[0])
        html = render_report(result, rec.without_truth(), cfg) if report and "data" in result else None
        return result, html, dict(rec.meta)
    except ConfigError as e:      # names its own file
        raise UserError(first_of(e)) from None
    except (RecordingError, DiagnosisError) as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise UserError(msg if str(path) in msg else f"{path}: {msg}") from None
    except (OSError, MemoryError) as e:
        raise UserError(f"{path}: {e}") from None
    except UserError:
        raise
    except Exception as e:  # noqa: BLE001 - a file must never end in a traceback (diagnosis.md)
        raise UserError(f"{path}: cannot diagnose this recording ({type(e).__name__}: {e})".splitlines()[0]) from None


def run(args) -> int:
    from backend.cli import UserError

    if args.batch is not None:
        if args.recording is not None:
            raise UserError("give either RECORDING or --batch DIR_OR_GLOB, not both")
        from backend.campaign.archive import run_batch

        return run_batch(args)
    if args.recording is None:
        raise UserError("give a RECORDING, 'generate', or --batch DIR_OR_GLOB")
    check_not_batch(args)
    if args.recording == "generate" and not Path("generate").exists():
        return _generate(args)
    if args.out is not None or args.seed != "0" or args.cases is not None:
        raise UserError("--out, --seed and --cases belong to 'qball diagnose generate' and --batch")
    path = Path(args.recording)
    show = _Progress(args.quiet, "diagnose")
    note = None if args.quiet else (lambda msg: print(msg, file=sys.stderr, flush=True))
    try:
        result, html, _ = diagnose_file(path, args.vehicle, args.baseline, bool(args.report), show, note,
                                        discovery=not getattr(args, "no_discovery", False))
    finally:
        show.close()
    text = json.dumps(result, indent=2)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(text)
    if html is not None:
        Path(args.report).parent.mkdir(parents=True, exist_ok=True)
        Path(args.report).write_text(html)
    if args.json or args.report:
        _print_summary(result)
    else:
        print(text)
    return 0


def _trim(rec, path: Path, cfg, baseline: list[str]) -> dict:
    from backend.recording_input import read_for_diagnosis
    from sim.diagnosis.trim import compare, hover_trim
    from sim.recording import RecordingError

    try:
        good = [hover_trim(read_for_diagnosis(Path(b), cfg.vehicle, b)[0], cfg.vehicle, Path(b).name) for b in baseline]
        flight = hover_trim(rec, cfg.vehicle, path.name)
        out = compare(flight, good, cfg.vehicle)
    except ValueError as e:       # RecordingError is one: each says which file and why
        raise RecordingError(str(e)) from None
    return {k: (v.tolist() if hasattr(v, "tolist") else v) for k, v in out.items()}


def _print_summary(result: dict) -> None:
    trim = result.get("hover_trim")
    if trim:
        print(f"{result['recording']}: hover trim against {len(trim['baseline'])} good flight(s): {trim['summary']} "
              f"(shift z: {', '.join(f'{c} {z:+.1f}' for c, z in zip(trim['channels'], trim['z']) if z is not None)})")
    f = result["findings"]
    untestable = result.get("selection", {}).get("untestable") or {}
    # what could not be checked is said on the summary line itself: "no findings" is only about the rest
    scope = (f" (not checked: {'; '.join(f'{e}: {why}' for e, why in untestable.items())})" if untestable else "")
    verdict = result.get("verdict")
    if verdict == "trim only":
        print(f"{result['recording']}: no model fit{scope}.")
        return
    if not f and verdict == "clean":
        print(f"{result['recording']}: the nominal model fits within the noise; no findings{scope}.")
        return
    n_disc = len(result.get("discovered") or [])
    print(f"{result['recording']}: {len(f)} finding(s)" + (f", {n_disc} discovered" if n_disc else "") + scope)
    for i, x in enumerate(f, 1):
        print(f"  {i}. {x['effect']}: {x['summary']}")
    for a in result.get("data", {}).get("anomalies") or []:
        print(f"  data: {a}")
    for x in result.get("discovered") or []:
        print(f"  discovered ({x['kind']}, {x['signal']}): {x['physics']}; held-out RMSE "
              f"{x['held_out']['rmse_before']:.3g} -> {x['held_out']['rmse_after']:.3g}")
    for x in (result.get("discovery") or {}).get("superseded") or []:
        print(f"  not a finding: {x['effect']} (superseded by {', '.join(x['by'])}: {x['reason']})")
    for x in result.get("outside_vocabulary") or []:
        print(f"  outside the vocabulary? {x['effect']} would fit, but {x['reason']}")
    for x in result.get("unexplained_mismatches") or []:
        print(f"  unexplained: {x['signal']} {x['t_start']:g}-{x['t_end']:g} s, {x['regime']}: "
              f"{x['rmse']:.3g} {x['unit']} against a noise of {x['noise_rmse']:.3g}")
