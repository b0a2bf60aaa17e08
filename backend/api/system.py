"""Health, status and the control lease."""
from __future__ import annotations

from fastapi import APIRouter, Depends, Header
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field

from backend.api.deps import get_state
from backend.security import require_token
from backend.state import ServerState

router = APIRouter(tags=["system"])


class Health(BaseModel):
    status: str
    loop_running: bool
    vehicle: str
    loop: dict


@router.get("/health", response_model=Health, responses={503: {"description": "the vehicle loop is not running"}})
def health(state: ServerState = Depends(get_state)):
    s = state.session
    body = {"status": "ok" if s.running.is_set() else "starting", "loop_running": s.running.is_set(),
            "vehicle": s.kind, "loop": s.timing.stats()}
    if s.error:
        body["status"] = "error"
        body["error"] = s.error
    return JSONResponse(body, status_code=200 if s.running.is_set() and not s.error else 503)


@router.get("/api/status")
def status(state: ServerState = Depends(get_state)):
    """Latest telemetry, loop timing, mission, recording and who holds control."""
    s = state.session
    return {"telemetry": s.snapshot(), "loop": s.timing.stats(), "mission": s.mission_name,
            "recording": s.recording_name, "control": state.authority.holder(), "vehicle": s.kind,
            "error": s.error, "gains_controller": s.gains.controller}


class AcquireRequest(BaseModel):
    operator: str = Field(min_length=1, max_length=64, description="a name shown to the other operators")


class LeaseOut(BaseModel):
    lease: str
    operator: str
    expires_in_s: float


@router.post("/api/control/acquire", response_model=LeaseOut, dependencies=[Depends(require_token)],
             responses={409: {"description": "another operator holds control"}})
def acquire(req: AcquireRequest, state: ServerState = Depends(get_state)):
    """Take control (one operator at a time). Send the lease as `X-Control-Lease` with every command."""
    lease = state.authority.acquire(req.operator)
    return {"lease": lease.id, "operator": lease.operator, "expires_in_s": state.authority.lease_s}


@router.post("/api/control/release", dependencies=[Depends(require_token)])
def release(x_control_lease: str | None = Header(None), state: ServerState = Depends(get_state)):
    state.authority.release(x_control_lease)
    return {"released": True}
