"""What the loops' process does so their ticks keep their 5 ms deadlines: the
loop thread's CPU priority, and garbage collection paced by the loops.

**Priority.** On a loaded machine (two diagnosis workers, a hundred telemetry
clients, the emulator: more runnable work than cores) a woken loop thread
waits its turn behind normal processes.  `raise_priority` puts the calling
thread (the loop's) in the real-time class (SCHED_FIFO) at `priority`, so it
runs as soon as its sleep ends; it sleeps most of each period (a tick computes
in ~0.3 ms of 5), and Linux keeps 5 % of every second for the rest anyway.
Where that is not permitted (no CAP_SYS_NICE, not Linux) the loop runs at
normal priority and /health says why.

**Garbage collection.** CPython's automatic full (generation 2) collection
walks every tracked object with the GIL held.  In the station that is
40-120 ms with the start-up heap
(numba, scipy, pydantic: ~2e5 objects) and still 6-15 ms with a hundred
telemetry clients' connections after that heap is frozen: two or three
missed 5 ms ticks each time, about once a second under load
(bench/bench_server.py).  So:

- once the loop is running, everything alive is frozen (`gc.freeze`): it lives
  as long as the server, and collections no longer walk it;
- the automatic full collection is switched off (the young generations still
  collect automatically: they hold only recent objects, well under a
  millisecond);
- the loop calls `after_tick` right after a tick, when it has most of the
  period to spare; at most every `full_every_s` that runs the full collection
  there, so cyclic garbage stays bounded and the pause is taken in the slack.

Process-wide (the collector is), whichever vehicle loop comes first does it.

**Phases.** Several vehicle loops in one process (`qball serve --vehicles N`) that start together would
wake together every period and queue for the interpreter's lock one behind the other, each hand-over a
scheduler wake-up on a loaded machine.  `first_deadline` spreads their ticks over the period instead: the
k-th loop of the process ticks at phase frac(k * 0.618...) of the period (the golden ratio's fraction
spaces any number of loops nearly evenly without knowing how many will come).
"""
from __future__ import annotations

import gc
import itertools
import math
import os
import threading
import time

_lock = threading.Lock()
_state = {"installed": False, "every_s": 10.0, "last": 0.0, "runs": 0, "worst_s": 0.0}
_GOLDEN_FRACTION = (math.sqrt(5.0) - 1.0) / 2.0
_EPOCH = time.monotonic()
_loops = itertools.count()


def first_deadline(period: float, now: float) -> float:
    """The first tick time (time.monotonic()) of the next loop of this process to start, at or after now: on
    its own phase of the period, apart from the other loops' (see the module doc)."""
    phase = (next(_loops) * _GOLDEN_FRACTION) % 1.0 * period
    return _EPOCH + phase + math.ceil((now - _EPOCH - phase) / period) * period


def apply_settings(state) -> None:
    """Keep deadlines in this process the server's way (`loop_realtime_priority`, `full_gc_every_s`), before
    its loops start: for `qball serve` and the benchmark standing in for it, not for a test process (its heap
    is every test's: a full collection there takes seconds, and it would run on a loop thread)."""
    for s in state.sessions.values():
        s.realtime_priority = state.settings.loop_realtime_priority
        s.full_gc_every_s = state.settings.full_gc_every_s


def install(full_every_s: float) -> None:
    """Freeze the heap alive now and hand full collections to the loops (idempotent; the shortest interval wins)."""
    with _lock:
        if not _state["installed"]:
            gc.collect()                        # garbage goes first: what is frozen is never collected
            gc.freeze()
            g0, g1, _ = gc.get_threshold()
            gc.set_threshold(g0, g1, 2**30)     # generation 2 only when after_tick asks
            _state.update(installed=True, every_s=full_every_s, last=time.monotonic())
        else:
            _state["every_s"] = min(_state["every_s"], full_every_s)


def after_tick(now: float) -> None:
    """Run the full collection if it is due (called by a loop right after its tick; now: time.monotonic())."""
    if not _state["installed"] or now - _state["last"] < _state["every_s"] or not _lock.acquire(blocking=False):
        return
    try:
        _state["last"] = now
        t0 = time.monotonic()
        gc.collect()
        dt = time.monotonic() - t0
        _state["runs"] += 1
        _state["worst_s"] = max(_state["worst_s"], dt)
    finally:
        _lock.release()


def stats() -> dict:
    """Full collections run by the loops and the longest, for /health."""
    return {"full_collections": _state["runs"], "full_collection_worst_ms": _state["worst_s"] * 1e3,
            "full_every_s": _state["every_s"] if _state["installed"] else None}


def lower_process_priority(nice: int, keep: tuple[int, ...] = ()) -> str:
    """Raise the niceness of every thread of this process but `keep` (kernel thread ids) by `nice` (Linux: niceness
    is per thread, and a new thread or process inherits its creator's).  The API process does this once its loop
    process is started (backend/loopproc.py): any user may lower their own priority, so the loops keep a normal
    user's best priority over the API, the view and the analyses without CAP_SYS_NICE.  What was done, in words."""
    if nice <= 0:
        return "the server's threads at normal priority (api_nice: 0)"
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return "the server's priority left as it is (no /proc/self/task: not Linux)"
    done = 0
    for tid in tids:
        if tid in keep:
            continue
        try:
            os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + nice))
            done += 1
        except OSError:
            pass
    return f"the server's {done} threads at niceness +{nice}, below the loop process"


def raise_priority(priority: int | None) -> str:
    """Put the calling thread in SCHED_FIFO at `priority` (1-99; None: leave it); what it runs at, in words."""
    if priority is None:
        return "normal (loop_realtime_priority: null)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))     # 0: the calling thread
    except (AttributeError, OSError) as e:
        why = getattr(e, "strerror", None) or "not available on this platform"
        return f"normal (real-time priority {priority} refused: {why}; needs CAP_SYS_NICE)"
    return f"real-time (SCHED_FIFO {priority})"
