"""Planner preview: plan a mission of a planned kind (sim/missions/: IDVD, ...) without flying it; the path appears in the 3D view.

A plan takes up to seconds of CPU, so it needs the operator token, runs in a
worker process (backend/workers.py: never beside the control loop), and one at a
time (429 while busy).
"""
from __future__ import annotations

import asyncio
import threading

import numpy as np
from fastapi import APIRouter, Depends, HTTPException, Request

from backend import workers
from backend.api.deps import StateDep
from sim.config import read_yaml
from sim.mission import MISSION_DIR
from sim.missions import REGISTRY, kind_of
from backend.api.missions import MISSION_SCHEMA, REFUSALS, read_mission
from backend.security import AUTH_RESPONSES, require_token
from backend.state import ServerState

router = APIRouter(prefix="/api/plan", tags=["planner"])
# the planner takes IDVD missions only: the schema says so, and its example is one (the thesis' obstacle mission)
PLAN_EXAMPLE = {**read_yaml(MISSION_DIR / "idvd_obstacle.yaml"), "name": "around_the_box"}
PLAN_DOC = {"requestBody": {"required": True, "content": {
    # the mission's keys as the upload's schema says them, kind idvd only (the model's own schema would claim
    # less than it accepts: pydantic takes 0 for false)
    "application/json": {"schema": {**MISSION_SCHEMA, "required": ["name", "kind"],
                                    "properties": {**MISSION_SCHEMA["properties"],
                                                   "kind": {"type": "string", "enum": [
                                                       k.name for k in REGISTRY.values() if k.flies == "reference"]}}},
                         "example": PLAN_EXAMPLE},
    "application/yaml": {"schema": {"type": "string", "pattern": "\\S"}}}}}
PREVIEW_POINTS = 300
_BUSY = threading.Lock()


def _show(m, result, state: ServerState) -> dict:
    report = result.to_dict()
    paths = []
    for ref in result.references().values():
        pos = np.asarray(ref.position)
        step = max(1, len(pos) // PREVIEW_POINTS)
        paths.append(pos[::step].round(4).tolist())
    state.last_plan = {"mission": m.name, "report": report, "paths": paths}
    if state.view:
        obstacles = [o.model_dump() for o in getattr(m, "obstacles", [])]
        for i, p in enumerate(paths):       # drawn beside the vehicles' own plans, not over them
            state.view.show_plan(np.array(p), obstacles, vehicle=f"preview{i}")
    return state.last_plan


@router.post("", openapi_extra=PLAN_DOC, dependencies=[Depends(require_token)],
             responses={**AUTH_RESPONSES, **REFUSALS, 429: {"description": "a plan is being computed; retry"}})
async def preview(request: Request, state: StateDep):
    """Plan an IDVD mission (JSON or YAML body): the report (cost terms, margins, feasible, why not) and the path."""
    m = await read_mission(request, state)
    if kind_of(m).flies != "reference":
        planned = [k.name for k in REGISTRY.values() if k.flies == "reference"]
        raise HTTPException(422, [{"loc": ["kind"], "msg": f"the planner takes the planned kinds: {', '.join(planned)} "
                                                           f"(a {m.kind} mission is not planned)", "type": "value_error"}])
    if not _BUSY.acquire(blocking=False):
        raise HTTPException(429, "a plan is being computed: retry when it is done", headers={"Retry-After": "2"})
    try:
        result = await asyncio.wrap_future(workers.submit(state.settings, workers.plan_job, m, state.sim.vehicle))
        return _show(m, result, state)
    finally:
        _BUSY.release()
