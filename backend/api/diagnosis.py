"""Mismatch diagnosis over REST: upload a recording (or name a stored one), follow the job, get JSON and report.

A diagnosis takes seconds to tens of seconds, so it runs as a job in a worker
process (backend/workers.py; never in the control loop's process): POST answers
at once with a job id; GET the job for its progress, then its result (the JSON of
diagnosis.md) and its self-contained HTML report; DELETE cancels it.

It costs the station CPU and memory, so it is guarded like a command: the
operator token (and the Origin check of backend/guard.py: a foreign page cannot
post a file), at most MAX_PENDING jobs waiting or running (429 beyond), at most
RATE_JOBS new jobs per RATE_WINDOW_S (429), an upload streamed to a private
folder with the size limit enforced while reading (413, nothing kept), and the
reader's budgets (rows, text, gzip ratio) on what the upload expands to.
"""
from __future__ import annotations

import collections
import os
import re
import secrets
import shutil
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from fastapi import APIRouter, Depends, HTTPException, Query, Request
from fastapi.responses import HTMLResponse

from backend import workers
from backend.api.deps import StateDep
from backend.guard import STREAMED_BODY_BYTES
from backend.security import AUTH_RESPONSES, require_token
from backend.state import ServerState

router = APIRouter(prefix="/api/diagnose", tags=["diagnosis"])
MAX_UPLOAD_BYTES = STREAMED_BODY_BYTES[("POST", "/api/diagnose")]
MAX_JOBS_KEPT = 20
MAX_PENDING = 2                 # queued + running
RATE_JOBS, RATE_WINDOW_S = 10, 60.0
READ_BUDGET = {"max_rows": 360_000, "max_bytes": 1_000_000_000}   # 30 min at 200 Hz

# the body is the recording (a stored one is named by ?recording= instead, and then the body is not read)
UPLOAD_DOC = {"requestBody": {"required": True, "content": {
    "text/csv": {"schema": {"type": "string", "minLength": 1, "pattern": "\\S"}},
    "application/gzip": {"schema": {"type": "string", "format": "binary", "minLength": 1}}}}}
RESPONSES = {**AUTH_RESPONSES, 404: {"description": "no such stored recording"},
             413: {"description": "upload too large"}, 422: {"description": "no recording given"},
             429: {"description": "too many diagnosis jobs; retry later"},
             507: {"description": "no space for the upload"}}


@dataclass
class Job:
    id: str
    recording: str
    status: str = "queued"          # queued, running, done, failed, cancelled
    progress: float = 0.0
    message: str = ""
    result: dict | None = None
    report_html: str | None = None
    error: str | None = None
    source: str = "stored"          # stored (a recording of this server) or upload
    started: float = field(default_factory=time.time)
    channel: workers.JobChannel | None = field(default=None, repr=False)
    future: object = field(default=None, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def finish(self, fut) -> None:
        """The worker's answer (a future's done callback)."""
        if fut.cancelled():
            out = {"status": "cancelled", "error": "cancelled by the operator"}
        else:
            try:
                out = fut.result()
            except Exception as e:  # noqa: BLE001 - a worker that died is a failed job, not a 500
                out = {"status": "failed", "error": f"the analysis worker stopped: {type(e).__name__}: {e}"}
        with self._lock:
            self.result, self.report_html = out.get("result"), out.get("report_html")
            self.error = out.get("error")
            if out["status"] == "done":
                self.progress, self.message = 1.0, "done"
            self.status = out["status"]

    def public(self) -> dict:
        if self.status in ("queued", "running") and self.channel is not None:
            live = self.channel.read()          # from the worker (a manager round trip): outside the lock
            with self._lock:
                if live.get("running") and self.status in ("queued", "running"):
                    self.status = "running"
                    self.progress, self.message = float(live["progress"]), live["message"]
        return {"job": self.id, "recording": self.recording, "source": self.source, "status": self.status,
                "progress": self.progress, "message": self.message, "error": self.error, "result": self.result,
                "started": self.started, "report": f"/api/diagnose/{self.id}/report" if self.report_html else None}


class Admission:
    """The job cap and the rate limit (clock injectable for tests)."""

    def __init__(self, clock=time.monotonic):
        self.clock = clock
        self.lock = threading.Lock()
        self.recent: collections.deque = collections.deque()

    def admit(self, jobs: dict[str, Job]) -> None:
        with self.lock:
            pending = sum(j.status in ("queued", "running") for j in jobs.values())
            if pending >= MAX_PENDING:
                raise HTTPException(429, f"{pending} diagnosis jobs are waiting or running (at most {MAX_PENDING}); "
                                         "retry when one is done", headers={"Retry-After": "10"})
            now = self.clock()
            while self.recent and now - self.recent[0] > RATE_WINDOW_S:
                self.recent.popleft()
            if len(self.recent) >= RATE_JOBS:
                wait = RATE_WINDOW_S - (now - self.recent[0])
                raise HTTPException(429, f"at most {RATE_JOBS} diagnosis jobs per {RATE_WINDOW_S:g} s; "
                                         f"retry in {wait:.0f} s", headers={"Retry-After": f"{max(1, int(wait))}"})
            self.recent.append(now)


def _jobs(state: ServerState) -> dict[str, Job]:
    return state.extras.setdefault("diagnosis_jobs", {})


def _admission(state: ServerState) -> Admission:
    return state.extras.setdefault("diagnosis_admission", Admission())


def _upload_dir(state: ServerState) -> Path:
    d = Path(state.settings.data_dir) / "uploads"
    d.mkdir(parents=True, exist_ok=True)
    os.chmod(d, 0o700)
    return d


def _upload_name(filename: str | None, gz: bool) -> str:
    """The operator's file name, reduced to a safe display name (never a path)."""
    base = re.split(r"[\\/]", filename or "")[-1]
    base = re.sub(r"[^A-Za-z0-9_.() -]+", "_", base).strip(" .")[:100]
    return base or ("upload.csv.gz" if gz else "upload.csv")


async def _receive_upload(request: Request, state: ServerState, filename: str | None) -> tuple[Path, str]:
    """Stream the body to a private file, enforcing the size limit while reading; (path, display name)."""
    folder = _upload_dir(state)
    fd, name = tempfile.mkstemp(prefix="upload-", dir=folder)
    path, size, head = Path(name), 0, b""
    try:
        with os.fdopen(fd, "wb") as f:
            async for chunk in request.stream():
                size += len(chunk)
                if size > MAX_UPLOAD_BYTES:
                    raise HTTPException(413, f"recording larger than {MAX_UPLOAD_BYTES} bytes")
                if len(head) < 2:
                    head += chunk[:2]
                f.write(chunk)
    except HTTPException:
        path.unlink(missing_ok=True)
        raise
    except OSError as e:
        path.unlink(missing_ok=True)
        raise HTTPException(507 if e.errno == 28 else 503, f"cannot keep the upload: {e.strerror}") from None
    except BaseException:
        path.unlink(missing_ok=True)
        raise
    if size == 0:
        path.unlink(missing_ok=True)
        raise HTTPException(422, [{"loc": ["body"], "msg": "send a recording as the body, or ?recording=NAME",
                                   "type": "value_error"}])
    gz = head[:2] == b"\x1f\x8b"
    final = path.with_name(path.name + (".csv.gz" if gz else ".csv"))
    path.rename(final)
    return final, _upload_name(filename, gz)


@router.post("", status_code=202, openapi_extra=UPLOAD_DOC, responses=RESPONSES,
             dependencies=[Depends(require_token)])
async def start(request: Request, state: StateDep, recording: str | None = Query(None, description="a stored recording's name"),
                filename: str | None = Query(None, max_length=255, description="an upload's file name, shown with its job")):
    """Diagnose a recording: send it as the body (CSV, or gzip-compressed CSV), or name a stored one."""
    jobs = _jobs(state)
    _admission(state).admit(jobs)
    if recording is not None:
        from backend.api.recordings import stored_recording
        path, cleanup, name = stored_recording(state, recording), False, recording
    else:
        path, name = await _receive_upload(request, state, filename)
        cleanup = True
    job = Job(secrets.token_urlsafe(12), name, source="upload" if cleanup else "stored")
    jobs[job.id] = job
    for old in sorted(jobs.values(), key=lambda j: j.started)[:-MAX_JOBS_KEPT]:
        if old.status not in ("queued", "running"):
            jobs.pop(old.id, None)
    job.channel = workers.channel()
    job.future = workers.submit(state.settings, workers.diagnosis_job, str(path), state.sim, name, READ_BUDGET,
                                 job.channel, cleanup)
    job.future.add_done_callback(job.finish)
    return {"job": job.id, "status": job.status, "recording": name}


@router.get("")
def list_jobs(state: StateDep):
    """Every job kept (the last MAX_JOBS_KEPT), oldest first, each with its own status; results left out."""
    return [{**j.public(), "result": None} for j in sorted(list(_jobs(state).values()), key=lambda j: j.started)]


@router.get("/{job_id}", responses={404: {"description": "no such job"}})
def status(job_id: str, state: StateDep):
    """Progress (0..1) and, when done, the diagnosis JSON (diagnosis.md keys)."""
    job = _jobs(state).get(job_id)
    if job is None:
        raise HTTPException(404, f"no diagnosis job '{job_id[:40]}'")
    return job.public()


@router.delete("/{job_id}", dependencies=[Depends(require_token)],
               responses={**AUTH_RESPONSES, 404: {"description": "no such job"}})
def cancel(job_id: str, state: StateDep):
    """Cancel a job: a queued one never starts, a running one stops at its next progress step."""
    job = _jobs(state).get(job_id)
    if job is None:
        raise HTTPException(404, f"no diagnosis job '{job_id[:40]}'")
    if job.status in ("queued", "running"):
        if job.future is not None and job.future.cancel():
            pass                                # its done callback marks it cancelled
        elif job.channel is not None:
            job.channel.cancel()
    return job.public()


@router.get("/{job_id}/report", response_class=HTMLResponse, responses={404: {"description": "no report (yet)"}})
def report(job_id: str, state: StateDep):
    job = _jobs(state).get(job_id)
    if job is None or job.report_html is None:
        raise HTTPException(404, f"no report for job '{job_id[:40]}' (yet)")
    return HTMLResponse(job.report_html)


def clear_uploads(state: ServerState) -> None:
    """Left-over uploads of a killed server."""
    shutil.rmtree(Path(state.settings.data_dir) / "uploads", ignore_errors=True)
