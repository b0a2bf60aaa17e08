"""Analysis off the control loop's process: planning, DOP maps, diagnosis, recording plots and exports in workers.

The 200 Hz loop is a thread of the server process; anything heavy there (a
diagnosis, a plan, parsing a long recording) competes with it for the GIL and
the cores: while one diagnosis ran on a thread, deadline misses went from 4 to
21 %.  So every analysis runs in a bounded pool of worker processes
(`concurrent.futures.ProcessPoolExecutor`, forkserver where the platform has
it, else spawn: never a fork of the threaded server), each worker at a lower
CPU priority (`analysis_nice`), so on a loaded machine the loop's process wins.

No worker outlives the server (issue 21: after SIGTERM or kill -9 the forkserver and its workers, up to
417 MB each, were re-parented to init): every worker, the re-planner and the job manager ask the kernel
to kill them when their parent dies (`die_with_parent`, PR_SET_PDEATHSIG); their parent is the
forkserver, which does the same at its start (backend/forkserver_guard.py) and is started from the
server's main thread (`start`); `shutdown` (at exit, after SIGTERM or SIGINT) kills the workers, busy or
not, rather than waiting for a diagnosis to finish.

Progress and cancellation cross the process boundary through a manager dict
per job (`JobChannel`): the worker writes its progress and reads the cancel
flag at each progress step.  The functions run in the workers are the
module-level `*_job` functions below: arguments and results are plain data.
"""
from __future__ import annotations

import atexit
import concurrent.futures as cf
import ctypes
import functools
import multiprocessing as mp
import os
import signal
import threading
from pathlib import Path

from sim.airframe import MAX_ROTORS

_POOL: cf.ProcessPoolExecutor | None = None
_REPLANNER: cf.ProcessPoolExecutor | None = None
_MANAGER = None
_LOCK = threading.Lock()


class JobCancelled(Exception):
    """Raised in a worker at its next progress step once the job is cancelled."""


PR_SET_PDEATHSIG = 1               # linux/prctl.h


def die_with_parent(sig: int = signal.SIGKILL) -> bool:
    """Have the kernel send sig to this process when its parent (the thread that started it) ends; True if set.

    Linux only (prctl); elsewhere nothing is set and False is returned.  A parent already gone (this
    process re-parented before the call) exits now."""
    parent = os.getppid()
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
            return False
    except (OSError, AttributeError):
        return False
    if os.getppid() != parent:         # re-parented already (never compare with 1: in a container the server may be pid 1)
        os._exit(1)
    return True


def _context():
    methods = mp.get_all_start_methods()
    return mp.get_context("forkserver" if "forkserver" in methods else "spawn")


def start() -> None:
    """Start the forkserver now, from the calling thread, guarded to die with it (backend/forkserver_guard.py).

    `qball serve` calls it from its main thread, which lives as long as the server (PR_SET_PDEATHSIG follows
    the thread that started the process).  Not called, the forkserver starts unguarded with the first job
    (as in tests, from whatever thread submits first: a guard there would die with that thread)."""
    ctx = _context()
    if ctx.get_start_method() == "forkserver":
        from multiprocessing import forkserver
        ctx.set_forkserver_preload(["__main__", "backend.forkserver_guard"])
        forkserver.ensure_running()


def ignore_interrupt() -> None:
    """In a worker process: Ctrl-C in the terminal reaches the whole process group, and the server stops its
    workers itself (`shutdown`); a worker interrupted mid-job would only print a traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _init_worker(nice: int) -> None:
    die_with_parent()
    ignore_interrupt()
    try:
        os.nice(nice)
    except (OSError, AttributeError):      # not permitted / not POSIX: run at the normal priority
        pass


def pool(settings=None) -> cf.ProcessPoolExecutor:
    """The server's worker pool (one per process, sized by the first settings that ask for it)."""
    global _POOL
    with _LOCK:
        if _POOL is None:
            workers = getattr(settings, "analysis_workers", 2)
            nice = getattr(settings, "analysis_nice", 10)
            _POOL = cf.ProcessPoolExecutor(max_workers=workers, mp_context=_context(),
                                           initializer=_init_worker, initargs=(nice,))
            atexit.register(shutdown)
        return _POOL


def submit(settings, fn, *args) -> cf.Future:
    return pool(settings).submit(fn, *args)


def replanner(settings=None) -> cf.ProcessPoolExecutor:
    """The IDVD re-planner: one worker process of its own, so a re-plan (a few ms, wanted now) never
    waits behind a diagnosis in the pool; warmed (planning imported and compiled) when first asked for."""
    global _REPLANNER
    with _LOCK:
        if _REPLANNER is None:
            _REPLANNER = cf.ProcessPoolExecutor(max_workers=1, mp_context=_context(), initializer=_init_worker,
                                                initargs=(getattr(settings, "analysis_nice", 10),))
            _REPLANNER.submit(_warm_planning)
            atexit.register(shutdown)
        return _REPLANNER


def _warm_planning() -> None:
    from sim.planning import replan  # noqa: F401 - imports and loads the compiled planner


def channel() -> "JobChannel":
    """A progress/cancel channel to hand to a worker job."""
    global _MANAGER
    with _LOCK:
        if _MANAGER is None:
            from multiprocessing.managers import SyncManager
            _MANAGER = SyncManager(ctx=_context())
            _MANAGER.start(die_with_parent)
        shared = _MANAGER.dict(progress=0.0, message="", cancel=False, running=False)
    return JobChannel(shared)


class JobChannel:
    """Progress (0..1, message) from the worker, the cancel flag to it; picklable (a manager proxy)."""

    def __init__(self, shared):
        self.shared = shared

    def report(self, fraction: float, message: str) -> None:
        """In the worker: progress; raises JobCancelled once the job is cancelled."""
        if self.shared.get("cancel"):
            raise JobCancelled()
        self.shared.update(progress=float(fraction), message=str(message), running=True)

    def cancel(self) -> None:
        self.shared["cancel"] = True

    def read(self) -> dict:
        try:
            return dict(self.shared)
        except (OSError, EOFError, BrokenPipeError):       # manager gone (server stopping)
            return {}


def shutdown() -> None:
    """Stop the workers (and the manager); the next submit starts a fresh pool."""
    global _POOL, _REPLANNER, _MANAGER
    with _LOCK:
        for p in (_POOL, _REPLANNER):
            if p is not None:
                workers = list((getattr(p, "_processes", None) or {}).values())
                p.shutdown(wait=False, cancel_futures=True)
                for w in workers:         # busy ones too: a diagnosis is not waited for
                    w.kill()
        _POOL = _REPLANNER = None
        if _MANAGER is not None:
            _MANAGER.shutdown()
            _MANAGER = None


# ---------------------------------------------------------------- the jobs (run in the workers)
def plan_job(mission, vehicle):
    """The mission kind's planner in a worker (sim/missions/<kind>.py `plan`): e.g. the IDVD PlanResult."""
    from sim.missions import kind_of
    return kind_of(mission).plan(mission, vehicle)


@functools.lru_cache(maxsize=1)
def _cameras():
    from sim.dop.cameras import CameraArray
    from sim.dop.config import load_camera_file
    cfg = load_camera_file()
    return cfg, CameraArray.from_config(cfg)


def dop_job(height_m: float, ideal: bool, model: str, n: int) -> dict:
    """The DOP map of the lab's cameras over the flyable zone, as the API answers it."""
    import numpy as np
    from sim.dop.maps import dop_map, summarize

    cfg, cams = _cameras()
    z = cfg.flyable_zone
    xs, ys = np.linspace(*z.x_m, n), np.linspace(*z.y_m, n)
    m = dop_map(cams, xs, ys, height_m, model=model, ideal=ideal)

    def grid(a):
        a = np.asarray(a, float)
        return [[None if not np.isfinite(v) else round(float(v), 4) for v in row] for row in a]
    return {"height_m": height_m, "model": model, "ideal": ideal, "x_m": xs.round(4).tolist(), "y_m": ys.round(4).tolist(),
            "pdop": grid(m.result.pdop), "hdop": grid(m.result.hdop), "vdop": grid(m.result.vdop),
            "visible_cameras": np.asarray(m.result.count).astype(int).tolist(), "stats": summarize(m.result)}


def diagnosis_job(path: str, sim_cfg, recording: str, budget: dict, ch: JobChannel, cleanup: bool) -> dict:
    """Read, diagnose and render one recording; {status, result, report_html, error, note}."""
    from backend.recording_input import read_for_diagnosis
    from sim.diagnosis import DiagnosisError, diagnose, render_report
    from sim.recording import RecordingError

    p = Path(path)
    try:
        ch.report(0.0, "reading the recording")
        rec, note = read_for_diagnosis(p, sim_cfg.vehicle, recording, **budget)
        if note:
            ch.report(0.0, note)
        from sim.diagnosis.parallel import FitPool
        from sim.diagnosis.settings import load_settings

        # this worker is already one (niced) process per analysis: a pool of its own only when the setting says
        with FitPool(load_settings().parallel.station_worker_processes) as pool:
            result = diagnose(rec, sim_cfg, progress=ch.report, name=recording, pool=pool)
        if note:
            result["note"] = note
        ch.report(0.99, "writing the report")
        html = render_report(result, rec, sim_cfg)
        return {"status": "done", "result": result, "report_html": html}
    except JobCancelled:
        return {"status": "cancelled", "error": "cancelled by the operator"}
    except (DiagnosisError, RecordingError) as e:
        return {"status": "failed", "error": str(e).replace(str(p), recording).splitlines()[0]}
    except MemoryError:
        return {"status": "failed", "error": f"{recording}: too large to diagnose on this station"}
    except Exception as e:  # noqa: BLE001 - a job reports its failure, the server carries on
        return {"status": "failed", "error": f"{type(e).__name__}: {e}".replace(str(p), recording).splitlines()[0]}
    finally:
        if cleanup:
            p.unlink(missing_ok=True)


PLOT_FIELDS = ["t", "mocap_x", "mocap_y", "mocap_z", "true_x", "true_y", "true_z", "cmd_x", "cmd_y", "cmd_z", "sonar",
               "mocap_roll", "mocap_pitch", "mocap_yaw", "true_roll", "true_pitch", "true_yaw", "est_roll", "est_pitch",
               *(f"pwm{i + 1}" for i in range(MAX_ROTORS)), "battery_v", "fsm_state", "wp_index"]   # the rotors it has


def _decimate(n: int, limit: int):
    """Evenly spaced sample indices, first and last included."""
    import numpy as np
    if n <= limit:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, limit).astype(int))


def plot_job(path: str, points: int) -> dict:
    """A recording decimated for the console's plots: {name, meta, summary, series}; RecordingError if unreadable."""
    import math

    import numpy as np
    from sim.readers import read_recording

    rec = read_recording(path)
    n = len(rec)
    idx = _decimate(n, points)
    series = {}
    for k in PLOT_FIELDS:
        if k in rec:
            series[k] = [None if math.isnan(v) else round(float(v), 5) for v in rec[k][idx]]
    t = rec["t"]
    summary = {"samples": n, "duration_s": float(t[-1] - t[0]) if n else 0.0}
    for k, label in (("mocap_z", "max_height_m"), ("true_z", "max_height_true_m")):
        if k in rec and n and np.isfinite(rec[k]).any():
            summary[label] = float(np.nanmax(rec[k]))
    if "battery_v" in rec and np.isfinite(rec["battery_v"]).any():
        b = rec["battery_v"][np.isfinite(rec["battery_v"])]
        summary["battery_start_v"], summary["battery_end_v"] = float(b[0]), float(b[-1])
    if "mocap_x" in rec:
        summary["mocap_lost_fraction"] = float(np.mean(np.isnan(rec["mocap_x"]))) if n else 0.0
    return {"name": Path(path).name, "meta": rec.meta, "summary": summary, "series": series}


def plot_json_job(path: str, points: int) -> bytes:
    """plot_job's answer as JSON bytes: encoded here, so the server only sends them (encoding ~0.1-0.2 s of
    a 4000-point plot would hold the server's event loop or its GIL)."""
    import json
    return json.dumps(plot_job(path, points), allow_nan=False, separators=(",", ":")).encode()


def mcap_job(path: str, out: str, rate_hz: float | None) -> None:
    """A recording as MCAP (backend/formats/mcap_export.py) into `out`; RecordingError if unreadable."""
    from backend.formats.mcap_export import export_mcap
    from sim.readers import read_recording
    export_mcap(read_recording(path), out, rate_hz)


def tune_job(path: str, sim_cfg, gains, rules, recording: str, budget: dict, ch: JobChannel) -> dict:
    """`qball tune` on one stored recording, for the vehicle and gains in force: {status, result, error}.

    result: {report (backend/tuning.py), gains (the proposal as a dict), steps_png (base64 PNG)}."""
    import base64
    import tempfile

    from backend.tuning import TuneError, step_plot, tune_from_recordings

    try:
        ch.report(0.0, "reading the recording")
        out = tune_from_recordings([Path(path)], names=[recording], base_sim=sim_cfg, gains=gains, budget=budget,
                                   rules=rules, progress=ch.report)
        rep = out["report"]
        with tempfile.TemporaryDirectory() as d:
            png = Path(step_plot(rep, Path(d) / "steps.png")).read_bytes()
        return {"status": "done", "result": {"report": rep, "gains": rep["proposed"], "gains_yaml": out["gains_yaml"],
                                             "steps_png": base64.b64encode(png).decode()}}
    except JobCancelled:
        return {"status": "cancelled", "error": "cancelled by the operator"}
    except TuneError as e:
        return {"status": "failed", "error": str(e).replace(str(path), recording)}
    except MemoryError:
        return {"status": "failed", "error": f"{recording}: too large to tune from on this station"}
    except Exception as e:  # noqa: BLE001 - a job reports its failure, the server carries on
        return {"status": "failed", "error": f"{type(e).__name__}: {e}".replace(str(path), recording).splitlines()[0]}


def step_response_job(path: str, sim_cfg, gains) -> dict:
    """A recording's step responses per axis with the design's prediction for the gains in force, and the figure."""
    import base64
    import tempfile

    from sim.analysis.step_response import predicted_steps, step_figure, step_responses
    from sim.readers import read_recording

    rec = read_recording(path)
    flown = step_responses(rec)
    pred = predicted_steps(gains, sim_cfg.vehicle, sim_cfg.vehicle)
    with tempfile.TemporaryDirectory() as d:
        png = Path(step_figure(flown, {"predicted, gains in force (vehicle file)": pred}, Path(d) / "s.png",
                               title=f"{Path(path).name}: flown (estimated) against the design")).read_bytes()
    return {"name": Path(path).name, "flown": flown, "predicted": pred, "png": base64.b64encode(png).decode()}
