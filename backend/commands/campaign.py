"""`qball campaign CONFIG.yaml --out DIR`: many simulated flights on a Dask cluster, one Parquet table.

    qball campaign configs/campaigns/smoke.yaml --out runs/smoke [--workers N] [--scheduler tcp://HOST:8786]

The campaign file (backend/campaign/spec.py, e.g. configs/campaigns/) names the missions, vehicle files,
the parameters that vary and how (grid, random, Sobol, Latin hypercube) and what to do with each flight
(fly; fly_and_diagnose).  DIR/results.parquet has one row per flight (inputs, metrics, diagnosis verdict
and findings), DIR/*.png the summary figures.  Results are written in parts as flights finish
(DIR/parts/): running the same command again flies only what is missing.  Without --scheduler a local
Dask cluster of --workers processes (default: one per core) is started and stopped here.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from backend.campaign.engine import CONNECT_TIMEOUT_S


def register(sub) -> None:
    p = sub.add_parser("campaign", help="fly a campaign of simulated flights on a Dask cluster (Parquet table)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("config", type=Path, metavar="CONFIG.yaml", help="campaign file (e.g. configs/campaigns/smoke.yaml)")
    p.add_argument("--out", required=True, type=Path, metavar="DIR", help="output folder (results.parquet, figures)")
    add_cluster_options(p)
    p.add_argument("--no-figures", action="store_true", help="skip the summary figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def add_cluster_options(p) -> None:
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:8786",
                   help="join this running Dask scheduler (default: a local cluster started for the run)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes of the local cluster (default: one per core)")
    p.add_argument("--connect-timeout-s", type=float, default=CONNECT_TIMEOUT_S, metavar="S",
                   help=f"give up joining --scheduler after S seconds (default {CONNECT_TIMEOUT_S:g})")


def check_cluster_options(args) -> None:
    from backend.errors import UserError

    if args.workers is not None and args.scheduler:
        raise UserError("--workers sizes the local cluster; a --scheduler's cluster keeps its own workers")
    if args.workers is not None and not 1 <= args.workers <= 256:
        raise UserError(f"--workers must be in 1..256, got {args.workers}")
    if not 0 < args.connect_timeout_s <= 3600:
        raise UserError(f"--connect-timeout-s must be in (0, 3600] s, got {args.connect_timeout_s:g}")
    if args.scheduler is not None and not args.scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
        raise UserError(f"--scheduler {args.scheduler}: an address like tcp://HOST:8786")


def run(args) -> int:
    from backend.errors import UserError
    from backend.campaign.engine import ClusterError
    from backend.campaign.run import run_campaign
    from backend.errors import first_of
    from sim.config import ConfigError

    check_cluster_options(args)
    if not args.config.is_file():
        raise UserError(f"{args.config}: no such campaign file")
    try:
        summary = run_campaign(args.config, args.out, args.scheduler, args.workers, args.quiet,
                               figures=not args.no_figures, connect_timeout_s=args.connect_timeout_s)
    except ClusterError as e:
        raise UserError(str(e)) from None
    except ConfigError as e:      # names its file and field; the first of several problems, and how many more
        raise UserError(first_of(e)) from None
    print(json.dumps(summary))
    return 1 if summary["failed_on_cluster"] else 0
