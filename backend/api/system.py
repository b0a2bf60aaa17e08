"""Health, status and the control lease."""
from __future__ import annotations

import json

from fastapi import APIRouter, Depends, Header, HTTPException, Request
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field

from backend import deadlines, firstrun
from backend.api.deps import VEHICLE, VEHICLE_RESPONSES, StateDep
from backend.security import AUTH_RESPONSES, CONTROL_RESPONSES, Lease, require_control, require_token
from backend.state import ServerState

MAX_BEACON_BYTES = 1000

router = APIRouter(tags=["system"])


class Health(BaseModel):
    status: str = Field(description="ok; starting; warning (amber: e.g. Optitrack datagrams from another sender "
                                    "than Motive, dropped); error (red, 503: a loop stopped, storage, commands "
                                    "refused, the motion capture not trusted)")
    loop_running: bool
    vehicle: str
    loop: dict
    error: str | None = None
    storage_error: str | None = None
    vehicles: dict[str, str] = Field(default_factory=dict, description="each vehicle's loop: running, starting, "
                                                                          "or why it stopped")
    collector: dict = Field(default_factory=dict, description="full garbage collections the loops ran between ticks "
                                                              "(backend/deadlines.py)")
    loop_process: dict | None = Field(None, description="the loops' own process (backend/loopproc.py): pid, running, "
                                      "restarts, last_death (time, exit_code, why); null: the loops run in the "
                                      "server's process")
    safety: dict = Field(default_factory=dict, description="per vehicle on a link: which source feeds the pose, the "
                         "Optitrack frames refused and why, the commands refused or replaced by the land command")
    problems: list[str] = Field(default_factory=list, description="what makes the status 'error' (red: act now) or "
                                "'warning' (amber), in words")
    preparing: dict | None = Field(None, description="while a first run compiles the simulator (status 'starting', "
                                   "answered 200: nothing is wrong, Arm waits): progress_pct, phase, text")


@router.get("/health", response_model=Health, dependencies=[VEHICLE],
            responses={**VEHICLE_RESPONSES, 503: {"model": Health, "description": "the vehicle loop is not running, or flights "
                                                             "cannot be recorded (the error says why)"}})
def health(state: StateDep):
    s = state.session
    storage = s.probe_storage()
    # every vehicle's loop counts, so a stopped second vehicle is not hidden behind the first's "ok"
    loops = state.sessions.values()
    running, failed = all(v.running.is_set() for v in loops), any(v.error for v in loops)
    safety, red, amber = _link_safety(state.sessions)
    lp = state.loop_process
    if lp is not None and lp.deaths and lp.alive:
        amber.append(f"the control loop's process stopped at {lp.deaths[-1]['time']} ({lp.deaths[-1]['why']}) and "
                     f"was started again ({lp.restarts} restart{'s' if lp.restarts != 1 else ''}): the flights in "
                     "progress then ended")
    failed = failed or bool(red)
    preparing = firstrun.preparing(state)
    body = {"status": "error" if failed or storage else "warning" if amber and running else
            "ok" if running else "starting", "safety": safety, "problems": red + amber, "preparing": preparing,
            "loop_running": s.running.is_set(), "vehicle": s.kind, "loop": {**s.timing.stats(), "priority": s.priority},
            "error": s.error, "storage_error": storage, "collector": getattr(s, "collector", None) or deadlines.stats(),
            "vehicles": {n: v.error or ("running" if v.running.is_set() else "starting") for n, v in state.sessions.items()},
            "loop_process": None if lp is None else {**lp.report(), "api_priority": state.extras.get("api_priority")}}
    healthy = (running or preparing is not None) and not failed and not storage
    return JSONResponse(body, status_code=200 if healthy else 503)


def _link_safety(sessions) -> tuple[dict, list[str], list[str]]:
    """Each linked vehicle's pose source, refused frames and refused commands; the red and amber problems."""
    out, red, amber = {}, [], []
    for name, s in sessions.items():
        h = s.vehicle.health()
        if h is None:
            continue            # no link: the embedded simulator
        m, c = h.get("mocap") or {}, h.get("commands") or {}
        gate = m.get("gate") or {}
        refused = dict(gate.get("rejected") or {})
        if m.get("rejected_source"):
            refused["source"] = m["rejected_source"]
        out[name] = {"pose_source": m.get("feeding"), "mocap_trusted": gate.get("trusted", m.get("valid")),
                     "mocap_refused": refused, "mocap_last_refused": gate.get("last_reject", ""),
                     "mocap_untrusted_sender": m.get("last_rejected_source", ""),
                     "mocap_diverged": gate.get("diverged", ""), "commands": c}
        if c.get("refusing"):
            red.append(f"{name}: commands refused: {c.get('last_refusal')}")
        if gate.get("diverged"):
            red.append(f"{name}: motion capture not trusted: {gate['diverged']}")
        if m.get("source_rejected_recently"):
            amber.append(f"{name}: Optitrack datagrams from {m.get('last_rejected_source')}, not Motive "
                         f"({m.get('server')}): dropped ({m.get('rejected_source')} so far)")
        if gate.get("rejected_recently"):
            amber.append(f"{name}: implausible Optitrack frames refused: {gate.get('last_reject')}")
    return out, red, amber


@router.get("/api/status", dependencies=[VEHICLE], responses=VEHICLE_RESPONSES)
def status(state: StateDep):
    """Latest telemetry, loop timing, mission, recording and who holds control."""
    s = state.session
    return {"telemetry": s.snapshot(), "loop": s.timing.stats(), "mission": s.mission_name,
            "recording": s.recording_name, "control": state.authority.holder(), "vehicle": s.kind,
            "error": s.error, "storage_error": s.probe_storage(), "gains_controller": s.gains.controller,
            "preparing": firstrun.preparing(state)}


class AcquireRequest(BaseModel):
    operator: str = Field(min_length=1, max_length=64, pattern=r"^[\w][\w .@-]*$",
                          description="a name shown to the other operators (letters, digits, space, '.', '@', '-')")


class LeaseOut(BaseModel):
    lease: str
    operator: str
    expires_in_s: float


@router.post("/api/control/acquire", response_model=LeaseOut, dependencies=[Depends(require_token)],
             responses={**AUTH_RESPONSES, 409: {"description": "another operator holds control"}})
def acquire(req: AcquireRequest, request: Request, state: StateDep, x_control_lease: str | None = Header(None)):
    """Take control (one operator at a time), or renew it by sending the lease as `X-Control-Lease`.

    Send the lease with every command.  A name alone never gets the holder's lease back."""
    renewing = x_control_lease is not None and state.authority.holder_of(x_control_lease) is not None
    lease = state.authority.acquire(req.operator, x_control_lease)
    if not renewing:
        state.events.add(f"{lease.operator} took control", None, lease.operator)
    return {"lease": lease.id, "operator": lease.operator, "expires_in_s": state.authority.lease_s}


@router.post("/api/control/heartbeat", response_model=LeaseOut, responses=CONTROL_RESPONSES)
def heartbeat(state: StateDep,lease: Lease = Depends(require_control)):
    """Keep the lease alive (the console sends this while it is open); 409 once it has lapsed or been taken.

    Unlike acquire, a heartbeat never hands out a new lease: a console that lost control is told so."""
    return {"lease": lease.id, "operator": lease.operator, "expires_in_s": state.authority.lease_s}


@router.post("/api/control/release", dependencies=[Depends(require_token)], responses=AUTH_RESPONSES)
def release(state: StateDep,x_control_lease: str | None = Header(None)):
    """Give control back (only the holder's lease releases it)."""
    return {"released": _release(state, x_control_lease, "released control")}


def _release(state: ServerState, lease_id: str | None, words: str) -> bool:
    who = state.authority.holder_of(lease_id)
    done = state.authority.release(lease_id)
    if done:
        state.events.add(f"{who} {words}", None, who)
    return done


@router.post("/api/control/release-beacon", responses={**AUTH_RESPONSES, 413: {"description": "body too large"}},
             openapi_extra={"requestBody": {"required": True, "content": {"text/plain": {"schema": {
                 "type": "string", "example": '{"token": "TOKEN", "lease": "LEASE"}'}}}}})
async def release_beacon(request: Request, state: StateDep):
    """Give control back from a closing page: `navigator.sendBeacon` sends no headers, so the body (JSON, as
    text) carries `{"token": ..., "lease": ...}`; the token is checked as the header's is, and only the
    holder's lease releases.  The console sends it on `pagehide`."""
    body = await request.body()
    if len(body) > MAX_BEACON_BYTES:
        raise HTTPException(413, f"a release beacon is under {MAX_BEACON_BYTES} bytes")
    try:
        doc = json.loads(body.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        doc = None
    token, lease = (doc.get("token"), doc.get("lease")) if isinstance(doc, dict) else (None, None)
    if not isinstance(token, str) or not token:
        raise HTTPException(401, 'operator token required: a release beacon\'s body is JSON, {"token": ..., "lease": ...}')
    if not state.authority.token_ok(token):
        raise HTTPException(403, "operator token not valid")
    return {"released": _release(state, lease if isinstance(lease, str) else None,
                                 "released control (the console's page closed)")}
