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

from backend.errors import UserError, first_of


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
    add_jobs_option(p)
    from backend.commands.campaign import add_cluster_options

    add_cluster_options(p)
    p.set_defaults(func=run)


def add_jobs_option(p) -> None:
    """--jobs N: processes for the independent fits (sim/diagnosis/parallel.py); also `qball calibrate`'s."""
    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help="processes for the independent fits (candidates, cross-validation folds, left-out flights): "
                        "1 runs all in this process; default: configs/diagnosis/diagnosis.yaml "
                        "parallel.cli_worker_processes (0 = one per core); the result is the same at any N")


def fit_pool(args):
    """The command's FitPool from --jobs or the setting, its workers started (they come up while the files read)."""
    from sim.diagnosis.parallel import FitPool, resolve_jobs
    from sim.diagnosis.settings import load_settings

    if args.jobs is not None and args.jobs < 1:
        raise UserError(f"--jobs must be >= 1, got {args.jobs}")
    try:
        n = resolve_jobs(args.jobs, load_settings().parallel.cli_worker_processes)
    except ValueError as e:
        raise UserError(str(e)) from None
    return FitPool(n).start()


def check_not_batch(args) -> None:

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


def run_batch(args) -> int:
    """`--batch`: diagnose every file of an archive on a Dask cluster (backend/campaign/archive.py)."""
    import pyarrow as pa

    from backend.campaign.archive import changes_since_previous, diagnose_items, find_recordings, items, print_summary
    from backend.campaign.results import ResultStore
    from backend.campaign.engine import ClusterError, dask_client, run_tasks
    from backend.commands.campaign import check_cluster_options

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
            with dask_client(args.scheduler, args.workers, args.connect_timeout_s) as client:
                failed = run_tasks(client, diagnose_items, [[i] for i in todo], (args.vehicle, list(args.baseline)),
                                   write, len(todo), "diagnose", args.quiet)
        except ClusterError as e:
            raise UserError(str(e)) from None
    table, _ = store.gather([i["flight_id"] for i in todo_all])
    if "recorded_utc" in table.column_names:
        table = table.sort_by([("recorded_utc", "ascending")])
    table = table.append_column("change_since_previous", pa.array(changes_since_previous(table), pa.string()))
    store.save(table)
    print_summary(table)
    bad = sum(1 for e in table.column("error").to_pylist() if e) if "error" in table.column_names else 0
    print(f"{table.num_rows} files: reports in {reports}, table {store.table_path}"
          + (f"; {bad} could not be diagnosed (their error is in the table)" if bad else "")
          + (f"; {sum(len(b) for b, _ in failed)} not run by the cluster (re-run to retry)" if failed else ""))
    return 1 if failed else 0


def run(args) -> int:
    if args.batch is not None:
        if args.recording is not None:
            raise UserError("give either RECORDING or --batch DIR_OR_GLOB, not both")
        if args.jobs is not None:
            raise UserError("--jobs belongs to one RECORDING; --batch spreads its files with --workers N")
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
        with fit_pool(args) as pool:      # its workers start while the diagnosis' modules import
            from backend.diagnose_service import diagnose_file     # the diagnosis' imports only when it runs

            result, html, _ = diagnose_file(path, args.vehicle, args.baseline, bool(args.report), show, note,
                                            discovery=not getattr(args, "no_discovery", False), pool=pool)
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
