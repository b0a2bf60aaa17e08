"""A process pool for the diagnosis' independent fits: candidates of a forward step, cross-validation folds,
left-out calibration flights.

    with FitPool(jobs) as pool:                 # jobs=1: everything in this process, no pool
        shared = pool.share(ctx.cv)             # pickled once to a file; each worker loads it once
        fits = pool.map(task, shared, [(a, b), (c, d)])   # task(shared_obj, *args), results in order

`jobs` worker processes are started once per command (forkserver: the server imports the fitting modules
once, the workers fork from it, so a worker starts in milliseconds, not after a second of imports), each with
one BLAS thread (env vars before numpy imports, threadpoolctl once running): on a 2-core machine a BLAS pool
per worker only fights the other workers.  A shared object (a Model with its signals, a few MB) goes to the
workers as a file in the pool's temporary folder, read by each worker the first time a task names it and
kept (the last KEEP of them) for the tasks after: a forward step's dozen candidate fits and twenty fold fits
do not send the model twenty times.

Every task is a pure function of its shared object and its arguments (the fits are deterministic; the caches
inside a Model hold exact values), so jobs=1 and jobs=N give the same numbers bit for bit (a test checks).
"""
from __future__ import annotations

import contextlib
import functools
import multiprocessing as mp
import os
import pickle
import shutil
import tempfile
import threading
import uuid
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

BLAS_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
KEEP = 6                       # shared objects a worker keeps (a command shares one; a library caller may share more)
PRELOAD = ["numpy", "scipy.ndimage", "sim.diagnosis.fitting", "sim.diagnosis.selection",
           "sim.diagnosis.calibrate"]

_SHARED: dict[str, object] = {}     # in a worker: key -> the loaded object


def default_jobs() -> int:
    """One worker per core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:       # not on Linux
        return max(1, os.cpu_count() or 1)


def resolve_jobs(jobs: int | None, setting: int = 0) -> int:
    """The number of processes: `jobs` (a --jobs option) if given, else `setting` (0: one per core)."""
    n = setting if jobs is None else jobs
    if n < 0:
        raise ValueError(f"jobs must be >= 0 (0: one per core), got {n}")
    return default_jobs() if n == 0 else int(n)


def one_blas_thread():
    """A context with one BLAS thread, as in a worker: a threaded BLAS rounds J^T J of a long fit differently in
    the last bits, and a fit amplifies them; `qball` pins one thread anyway (backend/cli.py), a library caller
    that imported numpy first gets the workers' numbers too."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return contextlib.nullcontext()
    return threadpool_limits(1, user_api="blas")


def with_one_blas_thread(fn):
    """`fn` run inside `one_blas_thread` (diagnose, calibrate): the numbers do not depend on the caller's BLAS."""
    @functools.wraps(fn)
    def run(*args, **kwargs):
        with one_blas_thread():
            return fn(*args, **kwargs)
    return run


def _init_worker() -> None:
    for v in BLAS_VARS:
        os.environ[v] = "1"
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:     # the env vars, set before numpy was imported in the forkserver, hold it already
        return
    threadpool_limits(1)


def _load(path: str, key: str):
    obj = _SHARED.get(key)
    if obj is None:
        with open(path, "rb") as f:
            obj = pickle.load(f)
        _SHARED[key] = obj
        while len(_SHARED) > KEEP:
            _SHARED.pop(next(iter(_SHARED)))
    return obj


def _run(fn, path: str, key: str, args: tuple):
    return fn(_load(path, key), *args)


class Shared:
    """A handle to an object the tasks read: the object itself in process, its file and key for the workers."""

    def __init__(self, obj, path: str | None = None, key: str | None = None):
        self.obj, self.path, self.key = obj, path, key


class FitPool:
    """`jobs` worker processes (1: none, in process); created once per command, reused by every stage."""

    def __init__(self, jobs: int = 1):
        if int(jobs) < 1:
            raise ValueError(f"FitPool needs jobs >= 1, got {jobs}")
        self.jobs = int(jobs)
        self._ex: ProcessPoolExecutor | None = None
        self._dir: Path | None = None

    @property
    def parallel(self) -> bool:
        return self.jobs > 1

    def start(self) -> "FitPool":
        """Start the workers now (they come up while this process reads its files); a no-op for jobs=1."""
        if self.parallel and self._ex is None:
            for v in BLAS_VARS:          # the forkserver inherits these before it imports numpy
                os.environ.setdefault(v, "1")
            ctx = mp.get_context("forkserver")
            ctx.set_forkserver_preload(PRELOAD)
            self._ex = ProcessPoolExecutor(self.jobs, mp_context=ctx, initializer=_init_worker)
            self._dir = Path(tempfile.mkdtemp(prefix="qball_fitpool_"))
            # each submit brings one worker up, and the first waits for the forkserver's imports: in a thread,
            # so that this process goes on with its own imports and files meanwhile
            threading.Thread(target=self._warm, args=(self._ex,), daemon=True).start()
        return self

    def _warm(self, ex: ProcessPoolExecutor) -> None:
        try:
            for _ in range(self.jobs):
                ex.submit(os.getpid)
        except RuntimeError:        # closed before its workers came up
            pass

    def share(self, obj) -> Shared:
        """A handle the tasks of `map` get their first argument from."""
        if not self.parallel:
            return Shared(obj)
        self.start()
        key = uuid.uuid4().hex
        path = self._dir / f"{key}.pkl"
        with open(path, "wb") as f:
            pickle.dump(obj, f, protocol=pickle.HIGHEST_PROTOCOL)
        return Shared(obj, str(path), key)

    def map(self, fn, shared: Shared, arglist: list[tuple]) -> list:
        """[fn(shared object, *args) for args in arglist], on the workers when there are two tasks or more."""
        arglist = [tuple(a) for a in arglist]
        if not self.parallel or len(arglist) < 2 or shared.path is None:
            with one_blas_thread():
                return [fn(shared.obj, *a) for a in arglist]
        self.start()
        futures = [self._ex.submit(_run, fn, shared.path, shared.key, a) for a in arglist]
        return [f.result() for f in futures]

    def close(self) -> None:
        if self._ex is not None:
            self._ex.shutdown(wait=True, cancel_futures=True)
            self._ex = None
        if self._dir is not None:
            shutil.rmtree(self._dir, ignore_errors=True)
            self._dir = None

    def __enter__(self) -> "FitPool":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


IN_PROCESS = FitPool(1)
