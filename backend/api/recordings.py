"""Recordings of every flight: list and download (CSV, recording.md format)."""
from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException
from fastapi.responses import FileResponse

from backend.api.deps import get_state
from backend.state import ServerState
from backend.store import NAME_RE

router = APIRouter(prefix="/api/recordings", tags=["recordings"])


@router.get("")
def list_recordings(state: ServerState = Depends(get_state)):
    active = state.session.recording_name
    out = []
    for p in sorted(state.recordings_dir.glob("*.csv"), reverse=True):
        st = p.stat()
        out.append({"name": p.name, "bytes": st.st_size, "modified": st.st_mtime, "recording_now": p.name == active})
    return out


@router.get("/{name}", response_class=FileResponse, responses={404: {"description": "no such recording"}})
def download(name: str, state: ServerState = Depends(get_state)):
    if not NAME_RE.match(name) or ".." in name or not name.endswith(".csv"):
        raise HTTPException(404, f"recording '{name}' does not exist")
    f = state.recordings_dir / name
    if not f.is_file():
        raise HTTPException(404, f"recording '{name}' does not exist")
    return FileResponse(f, media_type="text/csv", filename=name)
