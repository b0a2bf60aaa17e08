"""Recordings of every flight: list and download (CSV or, once finished and archived, .csv.gz; recording.md format).

Only regular files directly in the recordings folder are listed or served
(backend/compression.py): a symlink placed there (to /etc/passwd, say) is neither.
"""
from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException
from fastapi.responses import FileResponse

from backend import lanes
from backend.api.deps import StateDep
from backend.security import AUTH_RESPONSES, require_token
from backend.compression import is_recording_name, list_recordings as _files, resolve
from backend.state import ServerState
from backend.store import NAME_RE

router = APIRouter(prefix="/api/recordings", tags=["recordings"])


def recording_path(state: ServerState, name: str):
    """The file of a recording name (NAME.csv also finds its archived NAME.csv.gz), or a 404."""
    if not isinstance(name, str) or not NAME_RE.match(name) or ".." in name or not is_recording_name(name):
        raise HTTPException(404, f"recording '{str(name)[:100]}' does not exist")
    f = resolve(state.recordings_dir, name)
    if f is None:
        raise HTTPException(404, f"recording '{name}' does not exist")
    return f


@router.get("")
def list_recordings(state: StateDep):
    active = state.active_recordings()
    out = []
    for p in _files(state.recordings_dir):
        try:
            st = p.stat()
        except FileNotFoundError:
            continue      # archived between the listing and now
        out.append({"name": p.name, "bytes": st.st_size, "modified": st.st_mtime, "recording_now": p.name in active,
                    "compressed": p.name.endswith(".gz")})
    return out


@router.get("/{name}", response_class=FileResponse, dependencies=[Depends(require_token)],
            responses={404: {"description": "no such recording"}, **AUTH_RESPONSES,
                       503: {"description": "as many heavy requests as the station serves at once: retry"}})
async def download(name: str, state: StateDep):
    """The recording's file, streamed; a heavy request (backend/lanes.py: operator token, bounded in number)."""
    f = recording_path(state, name)
    gz = f.name.endswith(".gz")
    gate = lanes.heavy_gate(state)
    gate.enter()
    return lanes.HeldFileResponse(f, gate, media_type="application/gzip" if gz else "text/csv", filename=f.name)


stored_recording = recording_path      # the name the diagnosis API uses
