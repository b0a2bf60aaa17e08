"""Shared FastAPI dependencies.

`get_state` is the one place a route's vehicle is chosen: `?vehicle=NAME` (GET /api/fleet lists them) makes
`state.session` and `state.sim` that vehicle's, the first when absent.  A router whose routes act on a
vehicle adds `VEHICLE` to its dependencies, which documents the parameter and its 404.  Routes take the
state as `state: StateDep` (the `Annotated` alias below), never `Depends(get_state)` again.
"""
from typing import Annotated

from fastapi import Depends, HTTPException, Query, WebSocket, WebSocketException, status
from starlette.requests import HTTPConnection

from backend.state import ServerState

VEHICLE_NAME_MAX = 32
VEHICLE_RESPONSES = {404: {"description": "no such vehicle (GET /api/fleet lists them)"}}


async def get_state(conn: HTTPConnection) -> ServerState:
    # async (like every dependency here): it runs on the event loop, never waiting for a thread of anyio's
    # shared pool, so Land and Abort (async routes) need no thread at all (backend/heavy.py)
    state: ServerState = conn.app.state.qball
    name = conn.query_params.get("vehicle")
    try:
        return state.scoped(name)
    except KeyError:
        why = f"no vehicle '{name[:VEHICLE_NAME_MAX]}': this station flies {', '.join(state.sessions)}"
        if isinstance(conn, WebSocket):
            raise WebSocketException(status.WS_1008_POLICY_VIOLATION, why) from None
        raise HTTPException(404, why) from None


async def vehicle_query(vehicle: str | None = Query(None, min_length=1, max_length=VEHICLE_NAME_MAX,
                                              description="the vehicle (GET /api/fleet); default the first")) -> None:
    """Documents `?vehicle=`; get_state reads it."""


VEHICLE = Depends(vehicle_query)

#: A route's station state, scoped to its `?vehicle=`: `def route(state: StateDep)`.
StateDep = Annotated[ServerState, Depends(get_state)]
