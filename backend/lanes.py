"""Lanes of the API: Land and Abort on a path of their own, heavy requests bounded, validation off the event loop.

Sync (`def`) routes and dependencies run on anyio's one shared pool of 40 threads, and async ones on the
event loop; 44 plot requests once held all 40 threads waiting for workers and Land waited 103 s, and a
hostile YAML parsed on the event loop held every request 141 s.  So:

- **Safety lane.**  Land and Abort (backend/api/vehicle.py `safety_router`) are async routes whose
  dependencies are async too (backend/api/deps.py, backend/security.py): they need no thread of the
  shared pool.  The vehicle command itself waits (for the loop's next tick) on `SAFETY_LANE`, a few
  threads nothing else uses.
- **Heavy lane.**  Recording plots, MCAP exports and CSV downloads need the operator token and pass
  `HeavyGate` (`heavy_requests_max` at once; past it a 503 that says so, with Retry-After).  Their
  worker jobs (backend/workers.py) are awaited (`heavy_job`), never waited for on a thread, and
  their results come encoded (a plot as JSON bytes) or as a file streamed (`HeldFileResponse`).  A
  client that leaves cancels its job: a queued one never starts; a running one (a worker cannot be
  interrupted mid-read) ends unread, keeping its slot until then, so the gate bounds the workers'
  heavy jobs too; a download stops sending.
- **Validation lane.**  A mission's parse and validation (milliseconds for a station's missions, about
  0.1 s for the 12 KB hostile one; it stays in this process, as the worker pool may be busy with
  diagnoses for minutes) runs on `VALIDATION_THREADS` threads of its own, at most `VALIDATIONS_MAX`
  waiting (then 503): never on the event loop, never on the shared pool.  It is pure Python (PyYAML,
  the error formatting), which yields the GIL every switch interval, a tenth of a tick
  (backend/session.py), so the loop thread and the event loop keep running beside it.
"""
from __future__ import annotations

import asyncio
import concurrent.futures as cf
import threading
import time
from pathlib import Path

import anyio
from fastapi import HTTPException, Request
from fastapi.responses import FileResponse, Response

SAFETY_THREADS = 4          # Land / Abort of several vehicles at once (`Land all`), each waiting at most a tick
VALIDATION_THREADS = 2      # missions parsed and validated at once in this process
VALIDATIONS_MAX = 8         # parsed, validated or waiting; more: 503
RETRY_AFTER_S = 5           # what a refused heavy request is told to wait, s

SAFETY_LANE = cf.ThreadPoolExecutor(max_workers=SAFETY_THREADS, thread_name_prefix="safety")
_VALIDATION_LANE = cf.ThreadPoolExecutor(max_workers=VALIDATION_THREADS, thread_name_prefix="validate")


class ClientGone(Exception):
    """The client closed its connection before its heavy request was answered."""


class HeavyGate:
    """At most `limit` requests of a kind at once; the next is refused (503, in words), never queued."""

    def __init__(self, limit: int, what: str):
        self.limit, self.what = limit, what
        self.busy = 0
        self._lock = threading.Lock()

    def enter(self) -> None:
        with self._lock:
            if self.busy >= self.limit:
                raise HTTPException(503, f"{self.busy} {self.what} are being served, at most {self.limit} at once: "
                                         f"retry in {RETRY_AFTER_S} s", headers={"Retry-After": str(RETRY_AFTER_S)})
            self.busy += 1

    def leave(self) -> None:
        with self._lock:
            self.busy -= 1


def heavy_gate(state) -> HeavyGate:
    """The station's gate for plots, MCAP exports and downloads (sized by `heavy_requests_max`)."""
    gate = state.extras.get("heavy_gate")
    if gate is None:
        gate = state.extras.setdefault("heavy_gate", HeavyGate(
            state.settings.heavy_requests_max, "heavy requests (recording plots, MCAP exports, CSV downloads)"))
    return gate


def _validation_gate(state) -> HeavyGate:
    gate = state.extras.get("validation_gate")
    if gate is None:
        gate = state.extras.setdefault("validation_gate", HeavyGate(VALIDATIONS_MAX, "mission validations"))
    return gate


async def _client_gone(request: Request) -> None:
    while True:
        message = await request.receive()
        if message["type"] == "http.disconnect":
            return


async def heavy_job(request: Request, state, fn, *args, keep: bool = False, abandoned=None):
    """fn(*args) in an analysis worker as a heavy request: through the gate, awaited on the event loop.

    A client that leaves cancels the job (ClientGone): a queued job never starts; a running one keeps
    its gate slot until it ends, so the gate bounds the workers' heavy jobs, not only the answers.
    keep: on success the slot stays taken, for the response that streams the result (HeldFileResponse).
    abandoned: called once a job whose client left is over (e.g. to remove the file it wrote)."""
    from backend import workers
    gate = heavy_gate(state)
    gate.enter()
    fut = workers.submit(state.settings, fn, *args)
    job = asyncio.wrap_future(fut)
    gone = asyncio.ensure_future(_client_gone(request))
    held = True
    try:
        done, _ = await asyncio.wait({job, gone}, return_when=asyncio.FIRST_COMPLETED)
        if job in done:
            result = job.result()
            held = not keep
            return result
        if not fut.cancel():            # running: the slot is freed when it ends, nobody waits for it
            def over(_f):
                gate.leave()
                if abandoned:
                    abandoned()
            fut.add_done_callback(over)
            held = False
        elif abandoned:
            abandoned()
        job.cancel()
        raise ClientGone()
    finally:
        gone.cancel()
        if held:
            gate.leave()


async def validate(state, fn, *args):
    """fn(*args) on the validation lane (see the module doc); 503 when VALIDATIONS_MAX are already there."""
    gate = _validation_gate(state)
    gate.enter()
    try:
        return await asyncio.wrap_future(_VALIDATION_LANE.submit(fn, *args))
    finally:
        gate.leave()


async def safety(response: Response, fn, *args):
    """fn(*args) (a vehicle command that waits for the loop's next tick) on the safety lane; the response's
    `Server-Timing: safety;dur=MS` says how long that took in the server (bench/bench_hostile.py --land)."""
    t0 = time.perf_counter()
    out = await asyncio.get_running_loop().run_in_executor(SAFETY_LANE, fn, *args)
    response.headers["Server-Timing"] = f"safety;dur={1e3 * (time.perf_counter() - t0):.2f}"
    return out


class HeldFileResponse(FileResponse):
    """A streamed file that holds its HeavyGate slot until the last byte is sent or the client leaves (which
    stops the sending); remove: delete the file afterwards (an export made for this request)."""

    def __init__(self, path, gate: HeavyGate, remove: bool = False, **kw):
        super().__init__(path, **kw)
        self._gate, self._remove = gate, remove

    async def __call__(self, scope, receive, send):
        try:
            async with anyio.create_task_group() as tg:
                async def serve():
                    await super(HeldFileResponse, self).__call__(scope, receive, send)
                    tg.cancel_scope.cancel()

                async def watch():
                    while (await receive())["type"] != "http.disconnect":
                        pass
                    tg.cancel_scope.cancel()
                tg.start_soon(serve)
                tg.start_soon(watch)
        finally:
            self._gate.leave()
            if self._remove:
                Path(self.path).unlink(missing_ok=True)
