"""Controller gains and limits: read, change live (validated; applied between two ticks), presets.

A change is merged into the gains in force under the session's gains lock, so two
changes to different fields at once both take effect (none is lost), and it is
validated whole: the Field bounds of sim/control/gains.py, then the command-unit
rules of backend/gainrules.py for the vehicle flying, then the stability margins of
the linearized loops (backend/interlocks.py); the controller structure changes only
on the ground (409).

A vehicle on a link owns its gains unless the link layout carries them
(backend/link/layout.py): a change to a gain the layout does not carry is
refused with 409 (it is the vehicle's own, "onboard"); a change to carried
gains answers only once the vehicle reports the new version in force, or 504
after the layout's `gains_ack_timeout_s`.
"""
from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Body, Depends, HTTPException, Path as PathParam, Request
from pydantic import ValidationError

from backend import interlocks
from backend.api.deps import VEHICLE, VEHICLE_RESPONSES, StateDep
from backend.security import CONTROL_RESPONSES, require_control
from backend.state import ServerState
from backend.store import NAME_RE, StoreFull, check_name
from sim.control.gains import GainsConfig
from sim.config import merge_patch

router = APIRouter(prefix="/api/params", tags=["parameters"], dependencies=[VEHICLE], responses=VEHICLE_RESPONSES)
REFUSED = {422: {"description": "a value breaks its rule, or a loop would be unstable; the old gains stay in force"},
           409: {"description": "the gain is onboard the vehicle (its link layout does not carry it), or a "
                                "controller switch in flight"},
           504: {"description": "the vehicle did not report the change in force in time"}}
STORAGE = {503: {"description": "the presets folder cannot be written"}, 507: {"description": "it is full"}}


def gains_or_422(base: GainsConfig, patch: dict, vehicle, rules, link_errors=None) -> GainsConfig:
    """base + patch validated whole: Field bounds, then the link layout's limits (link_errors(new), for a
    vehicle whose layout carries gains) and the station's rules and loop margins, all reported together."""
    if not isinstance(patch, dict):
        raise HTTPException(422, [{"loc": ["body"], "msg": "expected an object of gain fields", "type": "type_error"}])
    try:
        new = GainsConfig.model_validate(merge_patch(base.model_dump(), patch))
    except ValidationError as e:
        raise HTTPException(422, [{"loc": list(x["loc"]), "msg": x["msg"].removeprefix("Value error, "),
                                   "type": x["type"]} for x in e.errors()]) from None
    errors = (link_errors(new) if link_errors else []) + interlocks.gain_errors(new, vehicle, rules, base)
    if errors:
        raise HTTPException(422, errors)
    return new


def _leaf_paths(patch: dict, prefix: str = "") -> list[str]:
    return [p for k, v in patch.items()
            for p in (_leaf_paths(v, f"{prefix}{k}.") if isinstance(v, dict) else [f"{prefix}{k}"])]


def onboard_gains(vehicle) -> tuple[str, ...] | None:
    """The gain paths the station can change on this vehicle: None for the simulator (all of them)."""
    return vehicle.gain_paths


def _refuse_onboard(vehicle, patch: dict) -> None:
    carried = onboard_gains(vehicle)
    if carried is None or not isinstance(patch, dict):
        return
    layout = vehicle.link.name
    if not carried:
        raise HTTPException(409, f"link layout '{layout}' carries no gains: they are the vehicle's own (onboard), "
                                 f"read-only at the station; fly a layout that carries them (e.g. "
                                 f"configs/link/thesis_gains.yaml) to tune them from here")
    onboard = [p for p in _leaf_paths(patch) if p not in carried]
    if onboard:
        raise HTTPException(409, f"{', '.join(onboard)}: onboard in link layout '{layout}', which carries only "
                                 f"{', '.join(carried)}")


def apply_gains_patch(state: ServerState, patch: dict) -> GainsConfig:
    """Validate gains in force + patch; on success swap them in at the next tick (on a link: and wait until the
    vehicle reports them in force).  Raises HTTPException 409, 422 or 504."""
    vehicle = state.session.vehicle
    _refuse_onboard(vehicle, patch)

    def build(cur: GainsConfig) -> GainsConfig:
        new = gains_or_422(cur, patch, state.sim.vehicle, state.settings.interlocks,
                           vehicle.gain_errors if onboard_gains(vehicle) else None)
        interlocks.check_structure_change(new, cur, state.session)
        return new

    new = state.session.patch_gains(build)
    if onboard_gains(vehicle):
        version = vehicle.gains_version
        timeout = vehicle.link.timing.gains_ack_timeout_s
        if not vehicle.wait_for(lambda: vehicle.gains_confirmed >= version, timeout):
            raise HTTPException(504, f"the vehicle has not reported gains version {version} in force after "
                                     f"{timeout:g} s (it reports {vehicle.gains_confirmed}): it may still fly "
                                     f"the previous gains; the link's health shows when it confirms")
    if state.view:
        state.view.refresh_gains(new)
    return new


def _preset_name(name: str) -> str:
    try:
        return check_name(name, "preset")
    except ValueError as e:
        raise HTTPException(422, [{"loc": ["path", "name"], "msg": str(e), "type": "value_error"}]) from None


@router.get("")
def get_params(state: StateDep):
    """The gains and limits in force (configs/gains/default.yaml layout, units in its comments)."""
    return state.session.gains.model_dump()


def inline_schema(model, partial: bool = False) -> dict:
    """The JSON schema of `model` with every $ref inlined (an OpenAPI body cannot point into its $defs);
    partial: of a patch of it (nothing required; still no extra keys)."""
    full = model.model_json_schema()
    defs = full.pop("$defs", {})
    drop = ("required", "title") if partial else ("title",)

    def walk(node):
        if isinstance(node, dict):
            if "$ref" in node:
                return walk(defs[node["$ref"].rsplit("/", 1)[-1]])
            return {k: walk(v) if k != "properties" else {n: walk(f) for n, f in v.items()}
                    for k, v in node.items() if k not in drop}
        if isinstance(node, list):
            return [walk(v) for v in node]
        return node
    return walk(full)


PATCH_DOC = {"requestBody": {"required": True, "content": {"application/json": {
    "schema": inline_schema(GainsConfig, partial=True), "example": {"limits": {"vlimit": 0.4}}}}}}


@router.patch("", dependencies=[Depends(require_control)], responses={**CONTROL_RESPONSES, **REFUSED},
              openapi_extra=PATCH_DOC)
def patch_params(request: Request, state: StateDep, patch: dict[str, Any] = Body(...)):
    """Change some gains; the whole new set takes effect at the next control tick, or none of it does."""
    from backend.station_log import flat_patch, log_event
    out = apply_gains_patch(state, patch).model_dump()
    log_event(state, f"{state.vehicle_name}: gains applied: {flat_patch(patch)}", request)
    return out


@router.get("/presets")
def list_presets(state: StateDep):
    return state.presets.names()


@router.post("/presets/{name:path}/load", dependencies=[Depends(require_control)],
             responses={**CONTROL_RESPONSES, 404: {"description": "no such preset"}, **REFUSED})
def load_preset(state: StateDep,name: str = PathParam(..., pattern=NAME_RE.pattern)):
    """Apply a stored preset (validated like a change)."""
    _preset_name(name)
    try:
        data = state.presets.load(name)
    except FileNotFoundError:
        raise HTTPException(404, f"preset '{name}' does not exist") from None
    except ValueError as e:
        raise HTTPException(422, [{"loc": ["preset", name], "msg": str(e), "type": "value_error"}]) from None
    return apply_gains_patch(state, data).model_dump()


@router.post("/presets/{name:path}", dependencies=[Depends(require_control)], status_code=201,
             responses={**CONTROL_RESPONSES, 422: {"description": "not a valid preset name"}, **STORAGE})
def save_preset(state: StateDep,name: str = PathParam(..., pattern=NAME_RE.pattern)):
    """Save the gains in force as a preset."""
    _preset_name(name)
    try:
        state.presets.save(name, state.session.gains.model_dump())
    except StoreFull as e:
        raise HTTPException(e.status, str(e)) from None
    return {"saved": name}
