"""Vehicle commands: arm a mission, take off, land, abort, disarm, guidance source.

Land, Abort and Disarm need only the operator token: they are never refused to an
authenticated operator, whoever holds the control lease (or none does).  Land on a
vehicle still on the ground disarms it (nothing to land: the recording closes, the
mission is no longer armed).  The rest needs the lease too; the refusals of
backend/interlocks.py apply.  Each command is written in the station's message log
with the operator who sent it (backend/station_log.py).
"""
from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Depends, HTTPException, Request, Response
from pydantic import BaseModel, Field

from backend import firstrun, interlocks, lanes
from backend.api.deps import VEHICLE, VEHICLE_RESPONSES, StateDep
from backend.security import AUTH_RESPONSES, CONTROL_RESPONSES, require_control, require_token
from backend.session import StorageError
from backend.station_log import log_event
from backend.state import ServerState
from backend.api.missions import mission_or_422
from backend.api.params import apply_gains_patch, onboard_gains
from sim.config import merge_patch
from sim.guidance.waypoints import ST_ABORTED, ST_INIT, ST_LANDED
from sim.missions import kind_of

router = APIRouter(prefix="/api/vehicle", tags=["vehicle"], dependencies=[Depends(require_control), VEHICLE],
                   responses={**CONTROL_RESPONSES, **VEHICLE_RESPONSES})
safety_router = APIRouter(prefix="/api/vehicle", tags=["vehicle"], dependencies=[Depends(require_token), VEHICLE],
                          responses={**AUTH_RESPONSES, **VEHICLE_RESPONSES})
STORAGE = {503: {"description": "the recordings folder cannot be written"},
           507: {"description": "the recordings folder is full"}}

TAKEOFF_THROTTLE = 0.6   # joystick throttle the console sends for "take off" (the FSM needs > 0.1)


class ArmRequest(BaseModel):
    mission: str = Field(min_length=1, description="name of a stored mission (GET /api/missions)")


class GuidanceRequest(BaseModel):
    source: Literal[0, 1] = Field(description="0 waypoint state machine, 1 trajectory (IDVD)")


@router.post("/arm", responses={404: {"description": "no such mission"},
                                409: {"description": "the vehicle is flying, or the mission's gains_overrides "
                                                     "are onboard gains its link layout does not carry"},
                                422: {"description": "the mission breaks a rule"},
                                504: {"description": "the vehicle did not confirm the mission's gains"}, **STORAGE})
def arm(req: ArmRequest, request: Request, state: StateDep):
    """Put a fresh vehicle on the floor with this mission loaded; a new recording starts.

    The recordings folder is checked first: when it cannot take the flight the answer is 507/503 naming
    it, and the vehicle is left as it was.  A refused arm leaves nothing armed: take-off is refused until
    an arm succeeds (the operator meant this mission, not the one armed before).  While a first run still
    prepares the simulator the answer is 409, saying how far it is."""
    firstrun.refuse_while_preparing(state)
    try:
        out = _arm(req, request, state)
    except HTTPException as e:
        state.session.arm_refused = f"{e.status_code}: {str(e.detail)[:200]}"
        raise
    state.session.arm_refused = None
    return out


def _arm(req: ArmRequest, request: Request, state: ServerState) -> dict:
    try:
        data = state.missions.load(req.mission)
    except (FileNotFoundError, ValueError):
        raise HTTPException(404, f"mission '{req.mission}' is not stored") from None
    m = mission_or_422(data, state)
    if interlocks.flight_state(state.session) not in interlocks.ON_GROUND:
        raise HTTPException(409, "the vehicle is flying: land or abort first")
    kind = kind_of(m)
    try:
        if kind.flies == "reference":
            return _arm_planned(m, state)
        gains, sim = _flight_configs(m, state)
        name = state.session.arm(m.name, kind.waypoints(m), start_position=kind.start_position(m), gains=gains,
                                 sim=sim, land_at_end=interlocks.land_at_end(m, state.settings.interlocks))
    except StorageError as e:
        raise HTTPException(e.status, str(e)) from None
    if state.view and gains is not None:
        state.view.refresh_gains(gains)
    log_event(state, f"{state.vehicle_name}: armed {m.name}, recording to {name}", request)
    return {"armed": m.name, "recording": name}


def _flight_configs(m, state: ServerState):
    """This flight's gains and simulator config with the mission's overrides (None: the station's)."""
    from sim.control.gains import GainsConfig
    from sim.config import SimConfig
    gains = sim = None
    sim_overrides, gains_overrides = kind_of(m).overrides(m)
    if sim_overrides:
        if state.session.kind != "sim":
            raise HTTPException(422, [{"loc": ["sim_overrides"], "msg": "a mission's sim_overrides apply to the "
                                       "simulator; the station flies the real vehicle", "type": "value_error"}])
        sim = SimConfig.model_validate(merge_patch(state.sim.model_dump(), sim_overrides))
    if gains_overrides and onboard_gains(state.session.vehicle) is not None:
        # a vehicle flies its own gains: the mission's go up the link like a console change, checked the
        # same way, and the mission arms only once the vehicle reports them in force (409, 422, 504 otherwise)
        apply_gains_patch(state, gains_overrides)
    elif gains_overrides:
        with state.session.gains_lock:
            gains = GainsConfig.model_validate(merge_patch(state.session.gains.model_dump(), gains_overrides))
    return gains, sim


def _arm_planned(m, state: ServerState) -> dict:
    """Plan the mission (its kind's planner); each vehicle takes off to its start, hovers, then follows its plan."""
    from backend.fleet import arm_planned
    out = arm_planned(m, state)
    for name, v in (out.get("vehicles") or {state.vehicle_name: {"recording": out.get("recording")}}).items():
        state.events.add(f"{name}: armed {m.name} ({kind_of(m).title}), recording to {v.get('recording')}", name)
    return out


@router.post("/takeoff", responses={**STORAGE, 409: {"description": "not armed: no mission, the last arm was "
                                                                   "refused, or the last flight has ended"}})
def takeoff(request: Request, state: StateDep):
    """Raise the throttle: the state machine takes off (after its 3 s initialise) and flies the mission."""
    firstrun.refuse_while_preparing(state)
    s = state.session
    if s.mission_name is None:
        raise HTTPException(409, "no mission armed: Arm a mission first (POST /api/vehicle/arm)")
    if getattr(s, "arm_refused", None):
        raise HTTPException(409, f"not armed: the last arm was refused ({s.arm_refused}); arm again before "
                                 "taking off")
    st = int(s.vehicle.state)
    if st in (ST_LANDED, ST_ABORTED):
        raise HTTPException(409, f"not armed: the last flight has ended ({'landed' if st == ST_LANDED else 'aborted'}); "
                                 "arm again before taking off")
    if interlocks.flight_state(state.session) == ST_INIT and state.session.recording_name is None:
        err = state.session.storage_error
        raise HTTPException(state.session.storage_status if err else 409,
                            f"this flight would not be recorded ({err or 'its recording has ended'}): arm again")
    state.session.set_input("land", 0)
    state.session.set_input("throttle", TAKEOFF_THROTTLE)
    log_event(state, f"{state.vehicle_name}: take off ({state.session.mission_name})", request)
    return {"throttle": TAKEOFF_THROTTLE}


@router.post("/start", responses=STORAGE)
def start(request: Request, state: StateDep):
    """Same as take-off: the state machine flies the waypoints once airborne."""
    return takeoff(request, state)


def _on_ground_armed(state: ServerState) -> bool:
    s = state.session
    return interlocks.flight_state(s) in interlocks.ON_GROUND and (s.mission_name is not None or
                                                                  s.recording_name is not None)


@safety_router.post("/land")
async def land(request: Request, response: Response, state: StateDep):
    """Land where the vehicle is (operator token; no lease needed).  A vehicle still on the ground is
    disarmed instead: `disarmed` is true, its recording closes and no mission is armed.

    Async, with async dependencies, on a lane of its own (backend/lanes.py): never queued behind plots,
    exports, uploads or validations."""
    if _on_ground_armed(state):
        try:
            rec = await lanes.safety(response, state.session.disarm)
            log_event(state, f"{state.vehicle_name}: disarmed on the ground (Land)"
                             + (f", recording {rec} closed" if rec else ""), request)
            return {"land": True, "disarmed": True, "recording": rec}
        except Exception:  # noqa: BLE001 - Land is never refused: if disarming fails, land as always
            pass
    await lanes.safety(response, state.session.set_input, "land", 1)
    log_event(state, f"{state.vehicle_name}: land", request)
    return {"land": True, "disarmed": False, **_nothing_flies(state)}


@safety_router.post("/abort")
async def abort(request: Request, response: Response, state: StateDep):
    """Motors off now (operator token; no lease needed; on the safety lane, as Land)."""
    await lanes.safety(response, state.session.set_input, "abort", 1)
    log_event(state, f"{state.vehicle_name}: abort, motors off", request, "warn")
    return {"abort": True, **_nothing_flies(state)}


def _nothing_flies(state: ServerState) -> dict:
    """Land and Abort while the simulator is still being prepared: taken as always, and the answer says that
    nothing flies yet (no vehicle can have been armed)."""
    prep = firstrun.preparing(state)
    return {"note": f"nothing flies: {prep['text']}"} if prep else {}


@safety_router.post("/disarm", responses={409: {"description": "the vehicle is flying: land or abort first"}})
def disarm(request: Request, state: StateDep):
    """Disarm a vehicle on the ground (operator token; no lease needed, like Land: it only makes the vehicle
    safer): the throttle down, its recording closed, no mission armed (Arm again to fly)."""
    if interlocks.flight_state(state.session) not in interlocks.ON_GROUND:
        raise HTTPException(409, "the vehicle is flying: Land (or Abort) first; it can be disarmed once on the ground")
    rec = state.session.disarm()
    log_event(state, f"{state.vehicle_name}: disarmed" + (f", recording {rec} closed" if rec else ""), request)
    return {"disarmed": True, "recording": rec}


@router.post("/guidance", responses={409: {"description": "no reference for that source"}})
def guidance(req: GuidanceRequest, request: Request, state: StateDep):
    """Switch the guidance source; the trajectory only while one is being fed."""
    interlocks.check_guidance(req.source, state.session)
    state.session.set_input("guidance", req.source)
    log_event(state, f"{state.vehicle_name}: guidance {'planned trajectory' if req.source else 'waypoint state machine'}",
              request)
    return {"guidance": req.source}
