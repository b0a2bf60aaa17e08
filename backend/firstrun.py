"""The one-line notice before numba compiles the simulator (a first run is otherwise silent for tens of seconds).

Numba caches compiled functions as `<module>.<fn>-<line>.pyXY.nbi` index files, for this package in
`sim.NUMBA_CACHE` (a folder per digest of the package's sources: sim/__init__.py), and recompiles a
module whose source is newer than its cache, so a module of the flight loop without an index file
newer than its source will be compiled now.
"""
from __future__ import annotations

import sys
from pathlib import Path

SIM = Path(__file__).resolve().parent.parent / "sim"
# the modules the 200 Hz flight tick compiles (a missing one, e.g. after a refactor, is skipped)
FLIGHT_MODULES = ["flight.py", "dynamics.py", "sensors.py", "environment.py", "rotation.py",
                  "control/estimator.py", "control/position.py", "control/attitude.py", "control/altitude.py",
                  "control/heading.py", "control/mixer.py", "guidance/waypoints.py"]
# measured on a 2-core machine: 25-40 s for `qball sim hover`, up to about 60 s for `qball serve`
NOTICE = "compiling the simulator (first run only, about 40 s; later runs start in a few seconds)..."


def _cache_dir(root: Path) -> Path:
    """Where numba caches the modules of `root`: the package's digest folder, or (another tree, e.g. a
    test's) its own `__pycache__` folders."""
    if root.resolve() == SIM.resolve():
        import sim
        if sim.NUMBA_CACHE is not None:
            return sim.NUMBA_CACHE
    return root


def modules_to_compile(root: Path | None = None) -> list[Path]:
    root = root or SIM
    cache = _cache_dir(root)
    out = []
    for rel in FLIGHT_MODULES:
        src = root / rel
        try:
            if "cache=True" not in src.read_text(encoding="utf-8"):
                continue
            stamp = src.stat().st_mtime
        except OSError:
            continue
        if not any(f.stat().st_mtime >= stamp for f in cache.rglob(f"{src.stem}.*.nbi")):
            out.append(src)
    return out


def notice_if_compiling(prog: str, stream=None) -> bool:
    """Print the notice (one line on stderr) when the flight loop has to be compiled; True if printed."""
    if not modules_to_compile():
        return False
    print(f"{prog}: {NOTICE}", file=stream or sys.stderr, flush=True)
    return True
