"""IDVD planner preview: plan a mission without flying it; the path appears in the 3D view."""
from __future__ import annotations

import numpy as np
from fastapi import APIRouter, Depends, HTTPException, Request

from backend.api.deps import get_state
from backend.api.missions import UPLOAD_DOC, mission_or_422, parse_document
from backend.state import ServerState
from sim.planning import plan_mission

router = APIRouter(prefix="/api/plan", tags=["planner"])
PREVIEW_POINTS = 300


@router.post("", openapi_extra=UPLOAD_DOC,
             responses={422: {"description": "not a valid IDVD mission; each error names its field"}})
async def preview(request: Request, state: ServerState = Depends(get_state)):
    """Plan an IDVD mission (JSON or YAML body): the report (cost terms, margins, feasible, why not) and the path."""
    m = mission_or_422(await parse_document(request), state)
    if m.kind != "idvd":
        raise HTTPException(422, [{"loc": ["kind"], "msg": "the planner takes kind: idvd", "type": "value_error"}])
    result = plan_mission(m, state.sim.vehicle)
    report = result.to_dict()
    paths = []
    for ref in result.references().values():
        pos = np.asarray(ref.position)
        step = max(1, len(pos) // PREVIEW_POINTS)
        paths.append(pos[::step].round(4).tolist())
    state.last_plan = {"mission": m.name, "report": report, "paths": paths}
    if state.view:
        obstacles = [o.model_dump() for o in getattr(m, "obstacles", [])]
        for p in paths:
            state.view.show_plan(np.array(p), obstacles)
    return state.last_plan
