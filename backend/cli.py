"""The `qball` console command: one subcommand per job, each in `backend/commands/`.

A subcommand module exposes `register(subparsers)`, which adds its parser and sets
`func` to a callable taking the parsed args and returning an exit code.  Errors a
user can fix (bad file, bad value) are raised as `UserError`/`ConfigError` and
printed as one line, never as a traceback.
"""
from __future__ import annotations

import argparse
import difflib
import importlib
import os
import sys

# The analyses multiply small matrices: a BLAS thread pool per core only fights the numba loops and the other
# process for the 2 cores (a diagnosis ran twice as slow with the default threading).  Before numpy is imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from backend.errors import UserError  # noqa: E402,F401  (the commands' error; also importable from here)
from sim.config import ConfigError  # noqa: E402

# Order is the order shown by `qball --help`.
COMMAND_MODULES = ["sim", "plan", "dop", "diagnose", "calibrate", "tune", "convert", "serve", "emulate", "mission",
                   "export", "campaign"]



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


def _subcommand_parser(parser: argparse.ArgumentParser, argv: list[str]) -> tuple[argparse.ArgumentParser, list[str]]:
    """The (sub)parser the words of argv lead to (`qball mission import ...`: mission's import), and its path."""
    path = []
    for tok in argv:
        if tok == "--":
            break
        subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not tok.startswith("-") and subs and tok in subs[0].choices:
            parser = subs[0].choices[tok]
            path.append(tok)
    return parser, path


def unknown_option(parser: argparse.ArgumentParser, argv: list[str]) -> str | None:
    """The error for the first --option the command does not have, naming it and the closest it has; None if
    every one is known (argparse itself then reports what is left, e.g. a missing required option)."""
    sub, path = _subcommand_parser(parser, argv)
    known = [o for o in sub._option_string_actions if o.startswith("--")]
    for tok in argv:
        if tok == "--":
            break
        if not tok.startswith("--") or tok == "--":
            continue
        name = tok.split("=", 1)[0]
        if any(k == name or (sub.allow_abbrev and k.startswith(name)) for k in known):
            continue
        near = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
        hint = f": did you mean {near[0]}?" if near else f" (it takes {', '.join(sorted(known)) or 'no options'})"
        return f"{sub.format_usage().rstrip()}\nqball {' '.join(path) + ': ' if path else ''}error: unknown option {name}{hint}"
    return None


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    why = unknown_option(parser, argv)
    if why:
        print(why, file=sys.stderr)
        return 2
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
    # run through the imported module (python -m backend.cli runs a second copy named __main__)
    from backend.cli import main as _main
    sys.exit(_main())
