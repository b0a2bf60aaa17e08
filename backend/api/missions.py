"""Missions: upload (JSON or YAML), validate against the vehicle's limits and the flyable zone, list, read."""
from __future__ import annotations

import json

import yaml
from fastapi import APIRouter, Depends, HTTPException, Request

from backend.api.deps import get_state
from backend.security import require_token
from backend.state import ServerState
from backend.store import MissionRejected, validate_mission

router = APIRouter(prefix="/api/missions", tags=["missions"])

MAX_MISSION_BYTES = 1_000_000

UPLOAD_DOC = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {"schema": {"type": "object"},
                                 "example": {"name": "square", "kind": "waypoints", "duration_s": 60,
                                             "waypoints": [{"x_m": 0, "y_m": 0, "height_m": 0.5, "wait_s": 5}]}},
            "application/yaml": {"schema": {"type": "string"}},
        },
    }
}


async def parse_document(request: Request):
    body = await request.body()
    if len(body) > MAX_MISSION_BYTES:
        raise HTTPException(413, f"mission larger than {MAX_MISSION_BYTES} bytes")
    ctype = request.headers.get("content-type", "application/json").split(";")[0].strip()
    try:
        text = body.decode("utf-8")
        if ctype in ("application/yaml", "application/x-yaml", "text/yaml", "text/plain"):
            return yaml.safe_load(text)
        return json.loads(text)
    except (UnicodeDecodeError, json.JSONDecodeError, yaml.YAMLError) as e:
        raise HTTPException(422, [{"loc": ["body"], "msg": f"not valid {'YAML' if 'yaml' in ctype else 'JSON'}: {e}",
                                   "type": "value_error"}]) from None


def mission_or_422(data, state: ServerState):
    """The validated mission (lab rules applied), or an HTTP 422 whose entries name field and rule."""
    try:
        return validate_mission(data, state.settings.flyable_zone, state.fsm)
    except MissionRejected as e:
        raise HTTPException(422, e.errors) from None
    except ValueError as e:
        raise HTTPException(422, [{"loc": ["name"], "msg": str(e), "type": "value_error"}]) from None


@router.post("", dependencies=[Depends(require_token)], openapi_extra=UPLOAD_DOC, status_code=201,
             responses={422: {"description": "the mission breaks a rule: each error names its field"}})
async def upload(request: Request, state: ServerState = Depends(get_state)):
    """Store a mission (waypoints with height, heading, wait time; or an IDVD goal with obstacles)."""
    m = mission_or_422(await parse_document(request), state)
    state.missions.save(m.name, m.model_dump(mode="json"))
    return {"stored": m.name, "kind": m.kind}


@router.get("")
def list_missions(state: ServerState = Depends(get_state)):
    out = []
    for name in state.missions.names():
        try:
            d = state.missions.load(name)
            out.append({"name": name, "kind": d.get("kind", "waypoints"), "description": d.get("description", ""),
                        "waypoints": len(d.get("waypoints", []))})
        except (OSError, yaml.YAMLError):
            continue
    return out


@router.get("/{name}")
def get_mission(name: str, state: ServerState = Depends(get_state)):
    try:
        return state.missions.load(name)
    except (FileNotFoundError, ValueError):
        raise HTTPException(404, f"mission '{name}' is not stored") from None
