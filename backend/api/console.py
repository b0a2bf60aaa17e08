"""What the operator console shows beyond telemetry: gains with units and bounds, mission progress,
recording plots, and the files other tools open (QGroundControl .plan, MCAP for Foxglove)."""
from __future__ import annotations

import math
import tempfile
import threading
from pathlib import Path
from typing import Literal

import numpy as np
import yaml
from fastapi import APIRouter, Depends, HTTPException, Query, Request
from fastapi.responses import FileResponse, JSONResponse, Response
from pydantic import BaseModel, Field

from backend import workers, interlocks, lanes
from backend.api.deps import VEHICLE, VEHICLE_RESPONSES, StateDep
from backend.api.missions import builtin_missions, mission_or_422
from backend.api.recordings import recording_path
from backend.security import AUTH_RESPONSES, require_token
from backend.state import ServerState
from backend.store import StoreFull, check_name
from sim.config import CONFIG_DIR
from sim.control.gains import GainsConfig
from sim.recording import RecordingError
from sim.missions import UnknownKind, kind_of

router = APIRouter(tags=["console"], dependencies=[VEHICLE], responses=VEHICLE_RESPONSES)
MAX_PLOT_POINTS = 4000
PLAN_PREVIEW_POINTS = 300
_plot_cache: dict[tuple, dict] = {}
_plot_lock = threading.Lock()


# ---------------------------------------------------------------- gains metadata
def _schema_leaves(schema: dict, defs: dict, prefix: str = ""):
    for key, prop in schema.get("properties", {}).items():
        path = f"{prefix}.{key}" if prefix else key
        if "$ref" in prop:
            prop = {**defs[prop["$ref"].split("/")[-1]], **{k: v for k, v in prop.items() if k != "$ref"}}
        if prop.get("type") == "object" and "properties" in prop:
            yield from _schema_leaves(prop, defs, path)
        else:
            yield path, prop


@router.get("/api/gains/meta")
def gains_meta(state: StateDep):
    """Every gain field: its loop group, unit, hard bounds (what PATCH /api/params accepts), slider range, and
    where it lives: `editable` at the station, or `onboard` (a link vehicle whose layout does not carry it)."""
    from backend.api.params import onboard_gains
    carried = onboard_gains(state.session.vehicle)
    schema = GainsConfig.model_json_schema()
    defs = schema.get("$defs", {})
    view = yaml.safe_load((CONFIG_DIR / "console" / "gains.yaml").read_text())
    units = view.get("fields", {})
    current = state.session.gains.model_dump()
    fields = []
    for path, prop in _schema_leaves(schema, defs):
        value = current
        for k in path.split("."):
            value = value.get(k) if isinstance(value, dict) else None
        kind = "list" if prop.get("type") == "array" else (
            "bool" if prop.get("type") == "boolean" else "enum" if "enum" in prop else
            "int" if prop.get("type") == "integer" else "number" if prop.get("type") == "number" else "text")
        lo = prop.get("minimum", prop.get("exclusiveMinimum"))
        hi = prop.get("maximum", prop.get("exclusiveMaximum"))
        item = prop.get("items", {}) if kind == "list" else {}
        info = units.get(path, {})
        ref = max((abs(v) for v in value), default=1.0) if isinstance(value, list) else abs(value or 0) \
            if isinstance(value, (int, float)) and not isinstance(value, bool) else 1.0
        smax = info.get("max", hi if hi is not None else (3 * ref if ref else 1.0))
        fields.append({"path": path, "kind": kind, "unit": info.get("unit", ""), "description": prop.get("description", ""),
                       "min": lo, "min_exclusive": "exclusiveMinimum" in prop, "max": hi,
                       "max_exclusive": "exclusiveMaximum" in prop, "enum": prop.get("enum"),
                       "length": prop.get("minItems") if kind == "list" else None,
                       "item_min": item.get("minimum", item.get("exclusiveMinimum")),
                       "slider": [info.get("min", 0 if lo is None or lo >= 0 else lo), smax],
                       "editable": carried is None or path in carried,
                       "where": "station" if carried is None or path in carried else "onboard"})
    _stable_slider_tops(fields, state)
    note = "" if carried is None else (
        f"the vehicle keeps its own gains (link layout '{state.session.vehicle.link.name}' carries none): shown "
        "read-only" if not carried else "gains marked onboard are the vehicle's own; the others go up the link and "
        "are in force once the vehicle reports them")
    return {"groups": view.get("groups", []), "fields": fields, "note": note}


SLIDER_BISECTIONS = 8          # halvings between the value in force and a refused top: 1/256 of the span
_tops_cache: dict[tuple, dict] = {}


def _stable_slider_tops(fields: list[dict], state: ServerState) -> None:
    """A slider ends where the station's checks stop accepting: for a gain a linearized loop depends on,
    the top is lowered to the largest value (the others held as they are) that a PATCH would accept, so
    the slider's own top is never refused as unstable."""
    from sim.config import merge_patch

    gains, vehicle, rules = state.session.gains, state.sim.vehicle, state.settings.interlocks
    key = (gains.model_dump_json(), vehicle.model_dump_json(), rules.model_dump_json())
    tops = _tops_cache.get(key)
    if tops is None:
        tops = {}
        in_loops = interlocks.loop_fields(gains, vehicle)
        current = gains.model_dump()

        def ok(path, v):
            patch: dict = {}
            node = patch
            keys = path.split(".")
            for k in keys[:-1]:
                node = node.setdefault(k, {})
            node[keys[-1]] = v
            try:
                new = GainsConfig.model_validate(merge_patch(current, patch))
            except ValueError:
                return False
            return interlocks.accepts(new, vehicle, rules, path)

        for f in fields:
            if f["kind"] not in ("number", "int") or f["path"] not in in_loops:
                continue
            lo_ok = current
            for k in f["path"].split("."):
                lo_ok = lo_ok[k]
            hi = float(f["slider"][1])
            if not isinstance(lo_ok, (int, float)) or hi <= lo_ok or ok(f["path"], hi):
                continue
            good, bad = float(lo_ok), hi
            for _ in range(SLIDER_BISECTIONS):
                mid = (good + bad) / 2
                good, bad = (mid, bad) if ok(f["path"], mid) else (good, mid)
            tops[f["path"]] = float(f"{good:.3g}") if ok(f["path"], float(f"{good:.3g}")) else good
        if len(_tops_cache) > 32:
            _tops_cache.clear()
        _tops_cache[key] = tops
    for f in fields:
        if f["path"] in tops:
            f["slider"] = [f["slider"][0], tops[f["path"]]]
            f["slider_limited_by"] = "stability"


# ---------------------------------------------------------------- mission progress and the map
@router.get("/api/mission/overview")
def mission_overview(state: StateDep):
    """The armed mission for the map and the progress line: waypoints, obstacles, the plan path, plan time."""
    s = state.session
    name = s.mission_name
    out = {"mission": name, "kind": None, "view": None, "shapes": {}, "waypoints": [], "obstacles": [], "plan": None,
           "zone": state.settings.flyable_zone.model_dump(), "recording": s.recording_name}
    if name is None:
        return out
    try:
        doc = state.missions.load(name)
    except (FileNotFoundError, ValueError, OSError):
        doc = {}
    try:
        kind = kind_of(doc)
    except UnknownKind:
        kind = None
    # what the console draws of it (sim/missions/<kind>.py: its view hints and shapes)
    out["kind"] = kind.name if kind else None
    out["view"] = kind.view_hints() if kind else None
    out["shapes"] = kind.shapes(doc) if kind else {}
    # what the vehicle flies (an IDVD mission: the hover at its start); the map also draws the plan
    out["waypoints"] = [{"x_m": w.x_m, "y_m": w.y_m, "height_m": w.height_m, "heading_deg": math.degrees(w.heading_rad),
                         "wait_s": w.wait_s} for w in s.waypoints]
    out["obstacles"] = doc.get("obstacles", [])
    feeder = s.feeder
    if feeder is not None:
        plan = feeder.plan
        ref = plan.reference
        pos = np.asarray(ref.position)
        step = max(1, len(pos) // PLAN_PREVIEW_POINTS)
        tau = feeder.tau
        duration = float(ref.t[-1]) + float(getattr(plan, "t_offset_s", 0.0))
        out["plan"] = {"path": pos[::step].round(4).tolist(), "duration_s": duration,
                       "hover_before_s": float(doc.get("hover_before_s", 0.0)),
                       "desired_time_s": doc.get("desired_time_s"),
                       "started": tau is not None, "plan_time_s": None if tau is None else float(tau),
                       "replans": len(feeder.replans)}
    return out


# ---------------------------------------------------------------- recording browser
HEAVY = {**AUTH_RESPONSES, 503: {"description": "as many heavy requests as the station serves at once: retry"}}


@router.get("/api/recordings/{name}/plot", dependencies=[Depends(require_token)],
            responses={404: {"description": "no such recording"}, 409: {"description": "still being written"},
                       422: {"description": "not a readable recording"}, **HEAVY})
async def recording_plot(request: Request, name: str, state: StateDep, points: int = Query(1500, ge=50, le=MAX_PLOT_POINTS)):
    """A recording decimated for plotting: the signals of the console's charts, metadata and a summary.

    Read in a worker process (a long flight is seconds of parsing): never beside the control loop; a heavy
    request (backend/lanes.py): operator token, bounded in number, cancelled if the client leaves, cached."""
    f = recording_path(state, name)
    if f.name in state.active_recordings():
        raise HTTPException(409, f"recording '{name}' is still being written: plot it once the flight has ended")
    st = f.stat()
    key = (str(f), st.st_mtime, st.st_size, points)
    with _plot_lock:
        if key in _plot_cache:
            return Response(_plot_cache[key], media_type="application/json")
    try:
        out = await lanes.heavy_job(request, state, workers.plot_json_job, str(f), points)
    except RecordingError as e:
        raise HTTPException(422, str(e).replace(str(f), f.name)) from None
    with _plot_lock:
        if len(_plot_cache) > 16:
            _plot_cache.clear()
        _plot_cache[key] = out
    return Response(out, media_type="application/json")


@router.get("/api/recordings/{name}/mcap", response_class=FileResponse, dependencies=[Depends(require_token)],
            responses={404: {"description": "no such recording"}, 422: {"description": "not a readable recording"},
                       **HEAVY})
async def recording_mcap(request: Request, name: str, state: StateDep, rate_hz: float | None = Query(None, gt=0, le=1000)):
    """The recording as MCAP (Foxglove): pose, transform, commands, PWM and battery as typed messages.

    Converted in a worker process (backend/workers.py), then streamed from its file; a heavy request
    (backend/lanes.py) until the last byte is sent."""
    f = recording_path(state, name)
    tmp = tempfile.NamedTemporaryFile(delete=False, suffix=".mcap", prefix="export-")
    tmp.close()
    try:
        await lanes.heavy_job(request, state, workers.mcap_job, str(f), tmp.name, rate_hz, keep=True,
                              abandoned=lambda: Path(tmp.name).unlink(missing_ok=True))
    except BaseException as e:
        Path(tmp.name).unlink(missing_ok=True)
        if isinstance(e, RecordingError):
            raise HTTPException(422, str(e).replace(str(f), f.name)) from None
        raise
    stem = f.name.removesuffix(".gz").removesuffix(".csv")
    return lanes.HeldFileResponse(tmp.name, lanes.heavy_gate(state), remove=True,
                                  media_type="application/octet-stream", filename=stem + ".mcap")


# ---------------------------------------------------------------- QGroundControl plans
# what import-plan reads of a .plan (sim/missions/qgc_plan.py): the file type and at least one mission item
PLAN_FILE_SCHEMA = {"type": "object", "required": ["fileType", "mission"], "properties": {
    "fileType": {"type": "string", "enum": ["Plan"]},
    "mission": {"type": "object", "required": ["items"],
                "properties": {"items": {"type": "array", "minItems": 1, "items": {
                    "type": "object", "required": ["type", "command", "frame", "params"], "properties": {
                        "type": {"type": "string", "enum": ["SimpleItem"]},
                        "command": {"type": "integer", "enum": [16, 21], "description": "16 NAV_WAYPOINT, 21 NAV_LAND"},
                        "frame": {"type": "integer", "enum": [1, 4], "description": "1 LOCAL_NED, 4 LOCAL_ENU"},
                        "params": {"type": "array", "minItems": 7, "maxItems": 7, "description":
                                   "[hold s, accept radius, pass radius, yaw deg, x, y, z] (m, the item's frame)",
                                   "prefixItems": [{}, {}, {}, {}, {"type": "number"}, {"type": "number"},
                                                   {"type": "number"}]}}}}}}}}
@router.get("/api/missions/{name}/plan", responses={404: {"description": "no such mission"},
                                                     422: {"description": "the mission does not map to a plan"}})
def mission_plan(name: str, state: StateDep, frame: Literal["ned", "enu"] = "ned"):
    """A stored mission as a QGroundControl .plan (local NED or ENU frame), as its kind maps it (422 with the
    kind's reason when it does not: an IDVD mission is a goal, not a list of points)."""
    from sim.missions.qgc_plan import FRAME_LOCAL_ENU, FRAME_LOCAL_NED, PlanError
    from sim.missions import mission_to_plan

    try:
        doc = state.missions.load(name)
    except (FileNotFoundError, ValueError):
        raise HTTPException(404, f"mission '{name}' is not stored") from None
    try:
        plan = mission_to_plan(doc, FRAME_LOCAL_NED if frame == "ned" else FRAME_LOCAL_ENU)
    except PlanError as e:
        raise HTTPException(422, [{"loc": ["mission"], "msg": str(e), "type": "value_error"}]) from None
    return JSONResponse(plan, headers={"Content-Disposition": f'attachment; filename="{name}.plan"'})


@router.post("/api/missions/import-plan", status_code=201, dependencies=[Depends(require_token)],
             openapi_extra={"requestBody": {"required": True, "content": {"application/json": {"schema": PLAN_FILE_SCHEMA}}}},
             responses={**AUTH_RESPONSES, 409: {"description": "a built-in mission has that name"},
                        422: {"description": "the plan does not map: the error names the item and the field"},
                        503: {"description": "the data folder cannot be written"},
                        507: {"description": "the data folder is full"}})
async def import_plan(request: Request, state: StateDep, name: str = Query(..., min_length=1, max_length=100,
                                                           description="name of the mission to store"),
                      duration_s: float | None = Query(None, gt=0, le=3600),
                      origin: str | None = Query(None, max_length=100, description=(
                          "the lab's origin 'LAT,LON[,ALT_M]' (degrees, m above sea level): needed to read a "
                          "plan in a global (latitude, longitude) frame"))):
    """Store a QGroundControl .plan as a mission of the kind it reads as (sim/missions/qgc_plan.py `plan_kind`),
    with the lab's rules applied.

    The answer names each item that was dropped (DO_* commands: camera, speed) in `dropped`, and says how the
    mission ends (`land_at_end`: true lands, false hovers on, null follows the station's settings)."""
    body = await request.body()
    m, notes = await lanes.validate(state, _plan_mission, body, name, duration_s, origin, state)  # off the loop
    if m.name in builtin_missions():
        raise HTTPException(409, f"'{m.name}' is a built-in mission and cannot be overwritten: import it under "
                                 "another name")
    try:
        state.missions.save(m.name, m.model_dump(mode="json"))
    except StoreFull as e:
        raise HTTPException(e.status, str(e)) from None
    doc = m.model_dump(mode="json")
    return {"stored": m.name, "kind": m.kind, "label": kind_of(m).summary(doc),
            "waypoints": len(doc.get("waypoints") or []), "land_at_end": m.land_at_end, "dropped": notes}


def _plan_mission(body: bytes, name: str, duration_s: float | None, origin: str | None, state: ServerState):
    """A QGroundControl .plan body as (a validated mission, the items dropped), or a 422 naming the
    item and field."""
    from sim.missions.qgc_plan import PlanError, parse_plan_text
    from sim.missions import convert_plan
    try:
        check_name(name, "name")
        where = None
        try:
            where = None if origin is None else tuple(float(v) for v in origin.split(","))
        except ValueError:
            raise PlanError(f"origin: '{origin}' is not LAT,LON[,ALT_M] (numbers, comma-separated)") from None
        plan = parse_plan_text(body.decode("utf-8", errors="replace"))
        doc, notes = convert_plan(plan, name, duration_s, where)
    except (PlanError, ValueError) as e:
        raise HTTPException(422, [{"loc": ["body"], "msg": str(e), "type": "value_error"}]) from None
    return mission_or_422(doc, state), notes


# ---------------------------------------------------------------- the 3D view's rate
class ViewMode(BaseModel):
    mode: Literal["low", "full"] = Field(description="low: the scene at view.low_rate_hz; full: at view.update_hz "
                                                     "(the console's 'off' does not load the view at all)")


def _view_state(state: ServerState) -> dict:
    v = state.view
    if v is None:
        return {"running": False, "mode": None, "rate_hz": None}
    return {"running": True, "mode": v.mode, "rate_hz": v.rate_hz, "clients": v.clients(), "updates": v.updates,
            "rates_hz": {"low": state.settings.view.low_rate_hz, "full": state.settings.view.update_hz}}


@router.get("/api/view")
def view_mode(state: StateDep):
    """The 3D view's mode and the rate its scene is sent at; `clients`: browsers showing it now."""
    return _view_state(state)


@router.post("/api/view", dependencies=[Depends(require_token)],
             responses={**AUTH_RESPONSES, 409: {"description": "the 3D view is not running (qball serve --no-view)"}})
def set_view_mode(req: ViewMode, state: StateDep):
    """Choose the 3D view's rate.  One scene serves every console, so the rate is the one chosen last.  It
    changes only the picture, so no lease is needed; the token is, since the rate costs the station CPU."""
    if state.view is None:
        raise HTTPException(409, "the 3D view is not running (qball serve was started with --no-view)")
    state.view.set_mode(req.mode)
    return _view_state(state)


@router.get("/api/console/config")
def console_config(state: StateDep):
    """Thresholds of the console's health lights (configs/console/health.yaml) in the vehicle's units."""
    from backend.interlocks import battery_levels
    h = yaml.safe_load((CONFIG_DIR / "console" / "health.yaml").read_text())
    return {"battery": battery_levels(state.sim.battery), "lease_s": state.authority.lease_s,
            "loop": {**h["loop"], "period_s": state.session.period}, "telemetry": h["telemetry"],
            "zone": state.settings.flyable_zone.model_dump(), "lab_bounds_m": state.settings.view.lab_bounds_m.model_dump()}
