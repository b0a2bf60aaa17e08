"""Shared FastAPI dependencies."""
from fastapi import Request

from backend.state import ServerState


def get_state(request: Request) -> ServerState:
    return request.app.state.qball
