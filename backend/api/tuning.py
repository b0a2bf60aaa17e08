"""Gains from a flight over REST: "Tune from this flight" as a job, and each recording's step responses.

POST /api/tune?recording=NAME starts `qball tune` (backend/tuning.py) on a stored recording for the vehicle
and the gains in force, as a job in a worker process (backend/workers.py; never the loop's process), guarded
like a diagnosis (operator token, a cap on pending jobs, a rate limit).  GET the job for its progress, then the
proposal: the report (margins, predicted steps and tracking, what was not tuned and why) and the proposed gains;
GET /api/tune/{id}/steps.png its figure.  Nothing here applies gains: the console sends the values the operator
ticks through PATCH /api/params (bounds, stability, confirmation over the link).
"""
from __future__ import annotations

import base64
import secrets

from fastapi import APIRouter, Depends, HTTPException, Query
from fastapi.responses import Response

from backend import workers
from backend.api.diagnosis import MAX_JOBS_KEPT, READ_BUDGET, Admission, Job
from backend.api.recordings import recording_path
from backend.security import AUTH_RESPONSES, require_token
from backend.state import ServerState
from backend.api.deps import StateDep
from sim.recording import RecordingError

router = APIRouter(tags=["tuning"])
RESPONSES = {**AUTH_RESPONSES, 404: {"description": "no such stored recording or job"},
             409: {"description": "the recording is still being written"},
             429: {"description": "too many analysis jobs; retry later"}}


class TuneJob(Job):
    def public(self) -> dict:
        out = super().public()
        if out.get("result"):
            out["result"] = {k: v for k, v in out["result"].items() if k != "steps_png"}
            out["steps"] = f"/api/tune/{self.id}/steps.png"
        return out


def _jobs(state: ServerState) -> dict[str, TuneJob]:
    return state.extras.setdefault("tune_jobs", {})


def _admission(state: ServerState) -> Admission:
    return state.extras.setdefault("tune_admission", Admission())


@router.post("/api/tune", status_code=202, responses=RESPONSES, dependencies=[Depends(require_token)])
def start(state: StateDep,recording: str = Query(..., max_length=255, description="a stored recording's name")):
    """Tune from a stored flight: identify the vehicle, design the loops, predict; the proposal is not applied."""
    path = recording_path(state, recording)
    if path.name in state.active_recordings():
        raise HTTPException(409, f"recording '{recording}' is still being written: tune from it once the flight has ended")
    jobs = _jobs(state)
    _admission(state).admit(jobs)
    job = TuneJob(secrets.token_urlsafe(12), recording)
    jobs[job.id] = job
    for old in sorted(jobs.values(), key=lambda j: j.started)[:-MAX_JOBS_KEPT]:
        if old.status not in ("queued", "running"):
            jobs.pop(old.id, None)
    job.channel = workers.channel()
    job.future = workers.submit(state.settings, workers.tune_job, str(path), state.sim, state.session.gains,
                                 state.settings.interlocks, recording, READ_BUDGET, job.channel)
    job.future.add_done_callback(job.finish)
    return {"job": job.id, "status": job.status, "recording": recording}


def _job(state: ServerState, job_id: str) -> TuneJob:
    job = _jobs(state).get(job_id)
    if job is None:
        raise HTTPException(404, f"tune job '{job_id[:40]}' does not exist")
    return job


@router.get("/api/tune/{job_id}", responses={404: {"description": "no such job"}})
def status(job_id: str, state: StateDep):
    """The job's progress, then its proposal (report and gains) or its error."""
    return _job(state, job_id).public()


@router.get("/api/tune/{job_id}/steps.png", responses={404: {"description": "no such job or not done"}},
            response_class=Response)
def steps_png(job_id: str, state: StateDep):
    """The flown step responses against the current and the proposed gains' predictions."""
    job = _job(state, job_id)
    if not job.result or "steps_png" not in job.result:
        raise HTTPException(404, f"tune job '{job_id[:40]}' has no figure (status {job.status})")
    return Response(base64.b64decode(job.result["steps_png"]), media_type="image/png")


@router.delete("/api/tune/{job_id}", dependencies=[Depends(require_token)], responses=RESPONSES)
def cancel(job_id: str, state: StateDep):
    job = _job(state, job_id)
    if job.channel is not None:
        job.channel.cancel()
    return job.public()


@router.get("/api/recordings/{name}/step_response", responses={404: {"description": "no such recording"},
                                                               409: {"description": "still being written"},
                                                               422: {"description": "not a readable recording"}})
def step_response(name: str, state: StateDep, figure: bool = Query(False, description="the PNG figure instead of the JSON")):
    """Per axis, the closed-loop step and frequency response estimated from the set point and the measured
    motion (sim/analysis/step_response.py), with the design's prediction for the gains in force.  In a worker."""
    f = recording_path(state, name)
    if f.name in state.active_recordings():
        raise HTTPException(409, f"recording '{name}' is still being written")
    try:
        out = workers.submit(state.settings, workers.step_response_job, str(f), state.sim,
                              state.session.gains).result()
    except RecordingError as e:
        raise HTTPException(422, str(e).replace(str(f), f.name)) from None
    except (ValueError, ArithmeticError, MemoryError) as e:       # a recording the estimate cannot use
        raise HTTPException(422, f"{f.name}: cannot estimate its step responses: {e}".splitlines()[0]) from None
    if figure:
        return Response(base64.b64decode(out["png"]), media_type="image/png")
    return {k: v for k, v in out.items() if k != "png"}
