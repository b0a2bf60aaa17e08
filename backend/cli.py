"""The `qball` console command: one subcommand per job, each in `backend/commands/`.

A subcommand module exposes `register(subparsers)`, which adds its parser and sets
`func` to a callable taking the parsed args and returning an exit code.  Errors a
user can fix (bad file, bad value) are raised as `UserError`/`ConfigError` and
printed as one line, never as a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

# The analyses multiply small matrices: a BLAS thread pool per core only fights the numba loops and the other
# process for the 2 cores (a diagnosis ran twice as slow with the default threading).  Before numpy is imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from sim.config import ConfigError  # noqa: E402

# Order is the order shown by `qball --help`.
COMMAND_MODULES = ["sim", "plan", "dop", "diagnose", "calibrate", "tune", "convert", "serve", "emulate", "mission",
                   "export", "campaign"]


class UserError(Exception):
    """An error caused by the user's input; printed as a single line."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="qball", description="Qball-X4 ground control station and simulator")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            mod = importlib.import_module(f"backend.commands.{name}")
        except ModuleNotFoundError as e:
            if e.name == f"backend.commands.{name}":
                continue  # subcommand not installed in this build
            raise
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except (UserError, ConfigError, FileNotFoundError) as e:
        print(f"qball {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    # run through the imported module, so the command modules' `backend.cli.UserError` is the one caught here
    from backend.cli import main as _main
    sys.exit(_main())
