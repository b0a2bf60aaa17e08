"""A first run: what numba has to compile, and how the commands say so while it does.

`qball serve` compiles the flight loop in a child process (`Warmup`: the console and /health answer at once,
Arm and Take off wait for the loop), `qball sim` behind one progress line (`compile_with_progress`), other
commands print a one-line notice (`notice_if_compiling`).  The planner, DOP and diagnosis compile on first use.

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
                  "control/estimator.py", "control/so3.py", "control/position.py", "control/attitude.py", "control/altitude.py",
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


# ------------------------------------------------------------------ compiling the flight loop, with its progress
PROGRESS_WORDS = "compiling the simulator (first run, cached after)"
PREPARING_WORDS = "preparing the simulator"


def _module_name(rel: str) -> str:
    return "sim." + rel[:-3].replace("/", ".")


def flight_dispatchers() -> list:
    """The compiled functions the modules of the flight loop define (numba dispatchers, in FLIGHT_MODULES order):
    what a first run compiles, the denominator of its progress."""
    import importlib

    from numba.core.registry import CPUDispatcher
    out = []
    for rel in FLIGHT_MODULES:
        name = _module_name(rel)
        try:
            mod = importlib.import_module(name)
        except ImportError:
            continue
        out += [v for v in vars(mod).values() if isinstance(v, CPUDispatcher) and v.py_func.__module__ == name]
    return out


def compile_flight(report=None) -> float:
    """Compile (or load from numba's cache) what the 200 Hz flight loop runs: a default `Flight` built and ticked
    once, as the station's loop does (the same argument types, whatever the vehicle's parameters).

    report(done, total) is called as each compiled function of the flight modules is ready (`flight_dispatchers`;
    a function the loop never calls stays uncounted until the end, when done == total).  Returns the seconds."""
    import time

    from numba.core import event

    t0 = time.perf_counter()
    tracked = flight_dispatchers()
    total = len(tracked)
    last = [-1]

    def tell(final=False):
        done = total if final else sum(1 for d in tracked if d.overloads)
        if report is not None and done != last[0]:
            last[0] = done
            report(done, total)

    class Listener(event.Listener):
        def on_start(self, e):
            pass

        def on_end(self, e):
            tell()

    listener = Listener()
    event.register("numba:compile", listener)
    try:
        tell()
        from sim.flight import Flight
        from sim.guidance.waypoints import Waypoint
        f = Flight(waypoints=[Waypoint(0.0, 0.0, 0.5)], seed=0)
        f.run(f.dt)
        f.tick()              # the station's per-tick path (sim.flight.tick_next's entry point)
    finally:
        event.unregister("numba:compile", listener)
    tell(final=True)
    return time.perf_counter() - t0


class ProgressLine:
    """The one line `qball sim` shows while it compiles: rewritten in place (carriage return) on a terminal; on
    anything else written once, its end ("done in N s") added when the compile ends."""

    def __init__(self, prog: str, stream=None):
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.head = f"{prog}: {PROGRESS_WORDS}: "
        if not self.tty:
            self.stream.write(self.head)
            self.stream.flush()

    def __call__(self, done: int, total: int) -> None:
        if self.tty:
            self.stream.write(f"\r{self.head}{percent(done, total)} %")
            self.stream.flush()

    def end(self, seconds: float) -> None:
        if self.tty:
            self.stream.write(f"\r{self.head}100 %, {seconds:.1f} s\n")
        else:
            self.stream.write(f"done in {seconds:.1f} s\n")
        self.stream.flush()


def percent(done: int, total: int) -> int:
    return int(100 * done / total) if total else 0


def compile_with_progress(prog: str, stream=None) -> bool:
    """`qball sim`'s first run: the flight loop compiled in this process behind one progress line; False (nothing
    printed, nothing done) when the cache already holds it."""
    if not modules_to_compile():
        return False
    line = ProgressLine(prog, stream)
    line.end(compile_flight(line))
    return True


class Warmup:
    """`qball serve` on a first run: the flight loop compiles into numba's cache in a child process (its own
    interpreter: the server's threads keep the GIL and answer at once), then `on_ready` starts the loops (they
    load the cache), and the warm-up is over once every loop runs.

    `status()` is what /health and /api/status say meanwhile (None once ready); `refuse()` is the 409 Arm and
    Take off answer while it lasts.  A child that fails only costs time: the loops start anyway and compile in
    this process as before, and its error is kept in `error`."""

    def __init__(self, on_ready, loops_running):
        import threading
        self.on_ready, self.loops_running = on_ready, loops_running
        self.done, self.total = 0, len(FLIGHT_MODULES)
        self.phase = "compiling"
        self.error: str | None = None
        self.ready = threading.Event()
        self._proc = None
        self._stopped = False
        self._thread = threading.Thread(target=self._run, name="simulator-warmup", daemon=True)

    def start(self) -> "Warmup":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stopped = True
        proc = self._proc
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()

    @property
    def percent(self) -> int:
        # the last per cent is the loops loading the cache and ticking: 99 until they run
        return min(percent(self.done, self.total), 99)

    def is_ready(self) -> bool:
        """The loops run (asked of them directly: /health must not say "ok" beside a preparing 99 % while the
        watcher below has not looked yet)."""
        if not self.ready.is_set() and self.phase == "starting" and self.loops_running():
            self.ready.set()
        return self.ready.is_set()

    def status(self) -> dict | None:
        if self.is_ready():
            return None
        what = ("compiling the flight loop: first run only, cached for the next" if self.phase == "compiling"
                else "starting the control loop")
        return {"progress_pct": self.percent, "phase": self.phase,
                "text": f"{PREPARING_WORDS}: {self.percent} % ({what})"}

    def refuse(self) -> None:
        """Raise the 409 of a command that needs the loop, while the warm-up lasts."""
        if not self.is_ready():
            from fastapi import HTTPException
            raise HTTPException(409, f"{PREPARING_WORDS}: {self.percent} % (compiling the flight loop, first run "
                                     "only): arm once it is ready; Land and Abort work meanwhile")

    def _run(self) -> None:
        import os
        import subprocess
        import time

        import sim
        env = dict(os.environ)
        if sim.NUMBA_CACHE is not None:
            env["QBALL_NUMBA_CACHE"] = str(sim.NUMBA_CACHE.parent)   # the very folder this server reads
        try:
            self._proc = subprocess.Popen([sys.executable, "-m", "backend.firstrun"], stdout=subprocess.PIPE,
                                          stderr=subprocess.PIPE, text=True, env=env)
            for line in self._proc.stdout:
                parts = line.split()
                if len(parts) == 3 and parts[0] == "progress":
                    self.done, self.total = int(parts[1]), max(1, int(parts[2]))
            err = self._proc.stderr.read()
            if self._proc.wait() != 0 and not self._stopped:
                self.error = f"the compile process failed ({(err.strip().splitlines() or ['no message'])[-1]}); " \
                             "the loop compiles in the server instead"
                print(f"qball serve: {self.error}", file=sys.stderr, flush=True)
        except OSError as e:
            self.error = f"the compile process could not start ({e}); the loop compiles in the server instead"
        if self._stopped:
            return
        self.phase = "starting"
        self.on_ready()
        while not self.loops_running() and not self._stopped:
            time.sleep(0.05)
        self.ready.set()


def refuse_while_preparing(state) -> None:
    """The one check Arm and Take off make: 409 in words while the simulator is still being prepared."""
    w = getattr(state, "warmup", None)
    if w is not None:
        w.refuse()


def preparing(state) -> dict | None:
    """What /health and /api/status say while the simulator is being prepared (None: it is ready, or no warm-up)."""
    w = getattr(state, "warmup", None)
    return w.status() if w is not None else None


def _child() -> int:
    """`python -m backend.firstrun`: compile the flight loop, one `progress DONE TOTAL` line per step on stdout."""
    def report(done, total):
        print(f"progress {done} {total}", flush=True)
    compile_flight(report)
    return 0


if __name__ == "__main__":
    sys.exit(_child())
