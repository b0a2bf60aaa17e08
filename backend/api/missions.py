"""Missions: upload (JSON or YAML), validate against the vehicle's limits and the flyable zone, list, read.

A document is parsed within bounds (size, depth, no YAML aliases; sim/safeyaml.py,
backend/guard.py) and every refusal is one entry per problem naming the field
(and, for YAML, its line).  Nothing is stored from a refused upload, and the
missions shipped with the station (configs/missions/) cannot be overwritten.
"""
from __future__ import annotations

import json

from fastapi import APIRouter, Depends, HTTPException, Path as PathParam, Request

from backend import lanes
from backend.api.deps import StateDep
from backend.guard import MAX_BODY_BYTES, too_deep
from backend.security import AUTH_RESPONSES, require_token
from backend.state import ServerState
from backend.store import NAME_RE, MissionRejected, StoreFull, check_name, validate_mission
from sim import missions as mission_kinds
from sim.safeyaml import YamlError, loads

router = APIRouter(prefix="/api/missions", tags=["missions"])
kinds_router = APIRouter(prefix="/api/mission-kinds", tags=["missions"])

MAX_MISSION_BYTES = MAX_BODY_BYTES
YAML_TYPES = ("application/yaml", "application/x-yaml", "text/yaml", "text/x-yaml", "text/plain")

_WAYPOINT = {"type": "object", "required": ["x_m", "y_m", "height_m"], "properties": {
    "x_m": {"type": "number"}, "y_m": {"type": "number"}, "height_m": {"type": "number"},
    "heading_deg": {"type": "number"}, "wait_s": {"type": "number"}}}
MISSION_SCHEMA = {"type": "object", "required": ["name"], "properties": {
    "name": {"type": "string", "pattern": "^[A-Za-z0-9][A-Za-z0-9_.-]{0,99}$"},
    "kind": {"type": "string", "enum": mission_kinds.names()}, "description": {"type": "string"},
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


async def read_body(request: Request) -> tuple[bytes, str]:
    """(body, content type): the request's bytes, bounded; nothing parsed (that is CPU work: parse_body)."""
    body = await request.body()
    if len(body) > MAX_MISSION_BYTES:
        raise HTTPException(413, f"mission larger than {MAX_MISSION_BYTES} bytes")
    return body, request.headers.get("content-type", "application/json").split(";")[0].strip().lower()


def parse_body(body: bytes, ctype: str):
    """(document, YAML text or None): the body as JSON, or as YAML for a YAML content type."""
    if not body.strip():
        raise _body_error("empty body: send a mission as JSON or YAML")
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


MAX_REPORTED_ERRORS = 50     # a refusal lists at most this many problems, then says how many more


class YamlLines:
    """Lines of the YAML nodes at pydantic error locations: the document is composed once, on first use,
    and each location is a walk down its path (linear in the document overall, whatever the error count;
    issue 21: re-composing it per error took 141 s for 12 KB)."""

    def __init__(self, text: bytes | None):
        self.text = text
        self._root = None
        self._composed = False

    def _tree(self):
        if not self._composed:
            self._composed = True
            try:
                import yaml
                self._root = yaml.compose(self.text.decode("utf-8"), Loader=yaml.SafeLoader)   # passed the bounded loader
            except Exception:  # noqa: BLE001 - a line number is a courtesy; the error stands without it
                self._root = None
        return self._root

    def line(self, loc: list) -> int | None:
        """The line of the node at loc, or of its nearest existing parent; None without YAML text."""
        if self.text is None:
            return None
        import yaml
        node = self._tree()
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


def refusal(errors: list[dict], yaml_text: bytes | None = None) -> list[dict]:
    """A refusal's entries: at most MAX_REPORTED_ERRORS, each with its YAML line, then one saying how many more."""
    lines = YamlLines(yaml_text)
    out = []
    for x in errors[:MAX_REPORTED_ERRORS]:
        line = lines.line(x["loc"])
        out.append({**x, "msg": f"line {line}: {x['msg']}" if line else x["msg"]})
    if len(errors) > MAX_REPORTED_ERRORS:
        out.append({"loc": ["body"], "msg": f"and {len(errors) - MAX_REPORTED_ERRORS} more problems "
                    f"(the first {MAX_REPORTED_ERRORS} are listed)", "type": "value_error"})
    return out


def mission_or_422(data, state: ServerState, yaml_text: bytes | None = None):
    """The validated mission (lab rules applied), or an HTTP 422 whose entries name field (and line) and rule."""
    try:
        return validate_mission(data, state.settings.flyable_zone, state.fsm, gains=state.session.gains,
                                sim=state.sim, rules=state.settings.interlocks)
    except MissionRejected as e:
        raise HTTPException(422, refusal(e.errors, yaml_text)) from None


def _parse_and_validate(body: bytes, ctype: str, state: ServerState):
    data, text = parse_body(body, ctype)
    return mission_or_422(data, state, text)


async def read_mission(request: Request, state: ServerState):
    """The request's mission, parsed and validated on the validation lane (backend/lanes.py), or a 4xx."""
    body, ctype = await read_body(request)
    return await lanes.validate(state, _parse_and_validate, body, ctype, state)


def builtin_missions() -> set[str]:
    from sim.mission import MISSION_DIR
    return {p.stem for p in MISSION_DIR.glob("*.yaml")}


@router.post("", dependencies=[Depends(require_token)], openapi_extra=UPLOAD_DOC, status_code=201,
             responses={**AUTH_RESPONSES, 409: {"description": "a built-in mission has that name"},
                        **REFUSALS, **STORAGE_RESPONSES})
async def upload(request: Request, state: StateDep):
    """Store a mission (waypoints with height, heading, wait time; or an IDVD goal with obstacles)."""
    m = await read_mission(request, state)
    if m.name in builtin_missions():
        raise HTTPException(409, f"'{m.name}' is a built-in mission and cannot be overwritten: "
                                 "upload it under another name")
    try:
        state.missions.save(m.name, m.model_dump(mode="json"))
    except StoreFull as e:
        raise HTTPException(e.status, str(e)) from None
    return {"stored": m.name, "kind": m.kind}


@router.get("")
def list_missions(state: StateDep):
    out = []
    builtin = builtin_missions()
    for name in state.missions.names():
        try:
            d = state.missions.load(name)
        except (OSError, ValueError):
            continue
        try:
            kind = mission_kinds.kind_of(d)
        except mission_kinds.UnknownKind:
            continue
        wps = d.get("waypoints", [])
        out.append({"name": name, "kind": kind.name, "label": kind.summary(d), "description": d.get("description", ""),
                    "waypoints": len(wps) if isinstance(wps, list) else 0, "builtin": name in builtin})
    return out


@kinds_router.get("")
def list_kinds():
    """The mission kinds this station flies (sim/missions/), in order, with what the console draws of each:
    `draws` (waypoints, plan, obstacles, circle), how it `flies` (the state machine's waypoints, or a planned
    reference), whether it maps to a QGroundControl .plan (`plan_file`, else `no_plan` says why)."""
    return mission_kinds.kinds()


@router.get("/{name:path}", responses={404: {"description": "no such mission"},
                                       422: {"description": "not a valid mission name"}})
def get_mission(state: StateDep,name: str = PathParam(..., description="a stored mission's name", pattern=NAME_RE.pattern)):
    try:
        check_name(name, "mission")
    except ValueError as e:
        raise HTTPException(422, [{"loc": ["path", "name"], "msg": str(e), "type": "value_error"}]) from None
    try:
        return state.missions.load(name)
    except (FileNotFoundError, ValueError):
        raise HTTPException(404, f"mission '{name}' is not stored") from None
