"""Missions: upload (JSON or YAML), validate against the vehicle's limits and the flyable zone, list, read.

A document is parsed within bounds (size, depth, no YAML aliases; sim/safeyaml.py,
backend/guard.py) and every refusal is one entry per problem naming the field
(and, for YAML, its line).  Nothing is stored from a refused upload, and the
missions shipped with the station (configs/missions/) cannot be overwritten.
"""
from __future__ import annotations

import json

from fastapi import APIRouter, Depends, HTTPException, Path as PathParam, Request

from backend.api.deps import get_state
from backend.guard import MAX_BODY_BYTES, too_deep
from backend.security import AUTH_RESPONSES, require_token
from backend.state import ServerState
from backend.store import NAME_RE, MissionRejected, StoreFull, check_name, validate_mission
from sim.safeyaml import YamlError, loads

router = APIRouter(prefix="/api/missions", tags=["missions"])

MAX_MISSION_BYTES = MAX_BODY_BYTES
YAML_TYPES = ("application/yaml", "application/x-yaml", "text/yaml", "text/x-yaml", "text/plain")

_WAYPOINT = {"type": "object", "required": ["x_m", "y_m", "height_m"], "properties": {
    "x_m": {"type": "number"}, "y_m": {"type": "number"}, "height_m": {"type": "number"},
    "heading_deg": {"type": "number"}, "wait_s": {"type": "number"}}}
MISSION_SCHEMA = {"type": "object", "required": ["name"], "properties": {
    "name": {"type": "string", "pattern": "^[A-Za-z0-9][A-Za-z0-9_.-]{0,99}$"},
    "kind": {"type": "string", "enum": ["waypoints", "idvd"]}, "description": {"type": "string"},
    "duration_s": {"type": "number"}, "waypoints": {"type": "array", "items": _WAYPOINT}}}
UPLOAD_DOC = {
    "requestBody": {
        "required": True,
        "content": {
            "application/json": {"schema": MISSION_SCHEMA,
                                 "example": {"name": "square", "kind": "waypoints", "duration_s": 60,
                                             "waypoints": [{"x_m": 0, "y_m": 0, "height_m": 0.5, "wait_s": 5}]}},
            # a YAML document, not an empty (or blank) one
            "application/yaml": {"schema": {"type": "string", "pattern": "\\S"}},
        },
    }
}
REFUSALS = {413: {"description": "body too large"},
            422: {"description": "not a valid mission: each error names its field (and line)"}}
STORAGE_RESPONSES = {503: {"description": "the data folder cannot be written"},
                     507: {"description": "the data folder is full"}}


def _body_error(msg: str) -> HTTPException:
    return HTTPException(422, [{"loc": ["body"], "msg": msg, "type": "value_error"}])


async def parse_document(request: Request):
    """(document, YAML text or None): the body as JSON, or as YAML for a YAML content type."""
    body = await request.body()
    if len(body) > MAX_MISSION_BYTES:
        raise HTTPException(413, f"mission larger than {MAX_MISSION_BYTES} bytes")
    if not body.strip():
        raise _body_error("empty body: send a mission as JSON or YAML")
    ctype = request.headers.get("content-type", "application/json").split(";")[0].strip().lower()
    if ctype in YAML_TYPES:
        try:
            return loads(body, "body", max_bytes=MAX_MISSION_BYTES), body
        except YamlError as e:
            raise _body_error(f"not valid YAML: {e.where}{e.reason}") from None
    why = too_deep(body)
    if why:
        raise _body_error(why)
    try:
        return json.loads(body.decode("utf-8")), None
    except UnicodeDecodeError as e:
        raise _body_error(f"not UTF-8 text (byte {e.start})") from None
    except json.JSONDecodeError as e:
        raise _body_error(f"not valid JSON: line {e.lineno}, column {e.colno}: {e.msg}") from None
    except RecursionError:
        raise _body_error("JSON nested too deeply") from None


def _yaml_line(text: bytes | None, loc: list) -> int | None:
    """The line of the YAML node at loc (a pydantic error location), or of its nearest existing parent."""
    if text is None:
        return None
    try:
        import yaml
        node = yaml.compose(text.decode("utf-8"), Loader=yaml.SafeLoader)   # text passed the bounded loader
    except Exception:  # noqa: BLE001 - a line number is a courtesy; the error stands without it
        return None
    line = node.start_mark.line + 1 if node is not None else None
    for part in loc:
        if isinstance(node, yaml.MappingNode):
            node = next((v for k, v in node.value if getattr(k, "value", None) == str(part)), None)
        elif isinstance(node, yaml.SequenceNode) and isinstance(part, int) and 0 <= part < len(node.value):
            node = node.value[part]
        else:
            node = None
        if node is None:
            break
        line = node.start_mark.line + 1
    return line


def mission_or_422(data, state: ServerState, yaml_text: bytes | None = None):
    """The validated mission (lab rules applied), or an HTTP 422 whose entries name field (and line) and rule."""
    try:
        return validate_mission(data, state.settings.flyable_zone, state.fsm, gains=state.session.gains,
                                sim=state.sim, rules=state.settings.interlocks)
    except MissionRejected as e:
        errors = []
        for x in e.errors:
            line = _yaml_line(yaml_text, x["loc"])
            errors.append({**x, "msg": f"line {line}: {x['msg']}" if line else x["msg"]})
        raise HTTPException(422, errors) from None


def builtin_missions() -> set[str]:
    from sim.mission import MISSION_DIR
    return {p.stem for p in MISSION_DIR.glob("*.yaml")}


@router.post("", dependencies=[Depends(require_token)], openapi_extra=UPLOAD_DOC, status_code=201,
             responses={**AUTH_RESPONSES, 409: {"description": "a built-in mission has that name"},
                        **REFUSALS, **STORAGE_RESPONSES})
async def upload(request: Request, state: ServerState = Depends(get_state)):
    """Store a mission (waypoints with height, heading, wait time; or an IDVD goal with obstacles)."""
    data, text = await parse_document(request)
    m = mission_or_422(data, state, text)
    if m.name in builtin_missions():
        raise HTTPException(409, f"'{m.name}' is a built-in mission and cannot be overwritten: "
                                 "upload it under another name")
    try:
        state.missions.save(m.name, m.model_dump(mode="json"))
    except StoreFull as e:
        raise HTTPException(e.status, str(e)) from None
    return {"stored": m.name, "kind": m.kind}


@router.get("")
def list_missions(state: ServerState = Depends(get_state)):
    out = []
    builtin = builtin_missions()
    for name in state.missions.names():
        try:
            d = state.missions.load(name)
        except (OSError, ValueError):
            continue
        wps = d.get("waypoints", [])
        out.append({"name": name, "kind": d.get("kind", "waypoints"), "description": d.get("description", ""),
                    "waypoints": len(wps) if isinstance(wps, list) else 0, "builtin": name in builtin})
    return out


@router.get("/{name:path}", responses={404: {"description": "no such mission"},
                                       422: {"description": "not a valid mission name"}})
def get_mission(name: str = PathParam(..., description="a stored mission's name", pattern=NAME_RE.pattern),
                state: ServerState = Depends(get_state)):
    try:
        check_name(name, "mission")
    except ValueError as e:
        raise HTTPException(422, [{"loc": ["path", "name"], "msg": str(e), "type": "value_error"}]) from None
    try:
        return state.missions.load(name)
    except (FileNotFoundError, ValueError):
        raise HTTPException(404, f"mission '{name}' is not stored") from None
