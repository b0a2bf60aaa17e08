"""Import a thesis flight log (`.mat` holding `qball_data`, signals x samples) as a Recording.

The row-to-column mapping and frame conversion are data (`configs/import/thesis_mat.yaml`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from pydantic import Field

from sim.config import CONFIG_DIR, _Strict, load
from sim.recording import Recording, RecordingError


class MatColumn(_Strict):
    name: str
    row: int = Field(ge=1, description="1-based row of qball_data")
    scale: float = 1.0


class MatTrim(_Strict):
    throttle_row: int = Field(ge=1)
    throttle_above: float
    impact_row: int = Field(ge=1)
    impact_above_m_s2: float = Field(gt=0)


class MatLayout(_Strict):
    variable: str
    rate_hz: float = Field(gt=0)
    trim: MatTrim
    columns: list[MatColumn]


def load_layout(path: str | Path | None = None) -> MatLayout:
    return load(MatLayout, path or CONFIG_DIR / "import" / "thesis_mat.yaml")


def import_thesis_mat(path: str | Path, layout: MatLayout | None = None, trim: bool = True) -> Recording:
    """Read `qball_data` from a .mat file; trim as the thesis' script does (throttle up .. touch-down)."""
    from scipy.io import loadmat

    layout = layout or load_layout()
    path = Path(path)
    try:
        mat = loadmat(path)
    except Exception as e:  # scipy raises several types for a bad file
        raise RecordingError(f"{path}: not a readable MATLAB file: {e}") from None
    if layout.variable not in mat:
        raise RecordingError(f"{path}: no variable '{layout.variable}' in the file")
    data = np.asarray(mat[layout.variable], float)
    need = max(c.row for c in layout.columns)
    if data.ndim != 2 or data.shape[0] < need:
        raise RecordingError(f"{path}: '{layout.variable}' has shape {data.shape}; the layout needs {need} rows")
    lo, hi = 0, data.shape[1]
    if trim:
        tr = layout.trim
        up = np.flatnonzero(data[tr.throttle_row - 1] > tr.throttle_above)
        if up.size:
            lo = int(up[0])
            hit = np.flatnonzero(np.abs(data[tr.impact_row - 1, lo:]) > tr.impact_above_m_s2)
            if hit.size:
                hi = lo + int(hit[0])
    cols = {c.name: data[c.row - 1, lo:hi] * c.scale for c in layout.columns}
    return Recording(cols, {"source": "thesis_mat", "file": path.name, "rate_hz": str(layout.rate_hz)})
