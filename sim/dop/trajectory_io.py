"""Read a path to analyse: a flight recording CSV, a planned path (JSON/NPZ) or an array.

Positions are in W (x North, y West, z Up), metres.

* CSV (``.csv`` / ``.csv.gz``, recording.md): ``#`` metadata lines, a header,
  rows.  Uses ``mocap_x, mocap_y, mocap_z`` (rows where the tracker lost the
  body are blank and skipped); if there are no mocap columns, ``true_x/y/z``
  (simulator ground truth) or plain ``x, y, z``.  Time from ``t`` if present.
* JSON: ``{"t": [...], "x": [...], "y": [...], "z": [...]}``, or a
  ``"position"``/``"points"``/``"xyz"`` list of [x, y, z], or a bare list of
  [x, y, z]; also accepted one level down under ``"trajectory"`` or ``"path"``.
* NPZ: arrays ``x, y, z`` or an (M,3) ``position``/``points``/``xyz``; ``t`` optional.
"""
from __future__ import annotations

import csv
import gzip
import io
import json
from pathlib import Path

import numpy as np

_COLUMN_SETS = (("mocap_x", "mocap_y", "mocap_z"), ("true_x", "true_y", "true_z"), ("x", "y", "z"))
_STACKED_KEYS = ("position", "points", "xyz", "pos")
_NEST_KEYS = ("trajectory", "path")


class TrajectoryError(ValueError):
    """A path file that cannot be read; the message names the file and the reason."""


def _finish(path, t, pts) -> tuple[np.ndarray, np.ndarray]:
    pts = np.asarray(pts, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise TrajectoryError(f"{path}: positions must be M x 3, got shape {pts.shape}")
    t = np.arange(len(pts), dtype=float) if t is None else np.asarray(t, dtype=float).ravel()
    if len(t) != len(pts):
        raise TrajectoryError(f"{path}: {len(t)} times but {len(pts)} positions")
    keep = np.isfinite(pts).all(axis=1) & np.isfinite(t)
    if not keep.any():
        raise TrajectoryError(f"{path}: no finite positions")
    return t[keep], pts[keep]


def _read_csv(path: Path):
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt", newline="") as f:
        lines = [ln for ln in f if not ln.startswith("#")]
    rows = list(csv.reader(io.StringIO("".join(lines))))
    if not rows:
        raise TrajectoryError(f"{path}: empty CSV")
    header = [h.strip() for h in rows[0]]
    cols = next((c for c in _COLUMN_SETS if all(k in header for k in c)), None)
    if cols is None:
        raise TrajectoryError(f"{path}: needs columns mocap_x,mocap_y,mocap_z (or true_x.., or x,y,z)")
    idx = [header.index(k) for k in cols]
    ti = header.index("t") if "t" in header else None

    def num(s):
        s = s.strip()
        return float(s) if s else np.nan

    try:
        data = [[num(r[i]) for i in idx] + ([num(r[ti])] if ti is not None else []) for r in rows[1:] if r]
    except (ValueError, IndexError) as e:
        raise TrajectoryError(f"{path}: bad number in CSV: {e}") from None
    a = np.array(data, dtype=float).reshape(-1, 3 + (ti is not None))
    return _finish(path, a[:, 3] if ti is not None else None, a[:, :3])


def _from_mapping(path, d):
    if all(k in d for k in "xyz"):
        return _finish(path, d.get("t"), np.column_stack([np.ravel(d[k]) for k in "xyz"]))
    for k in _STACKED_KEYS:
        if k in d:
            return _finish(path, d.get("t"), d[k])
    for k in _NEST_KEYS:
        if k in d and isinstance(d[k], (dict, list)):
            return _from_json_obj(path, d[k])
    raise TrajectoryError(f"{path}: expected keys x, y, z or one of {list(_STACKED_KEYS)}")


def _from_json_obj(path, obj):
    if isinstance(obj, list):
        return _finish(path, None, obj)
    if isinstance(obj, dict):
        return _from_mapping(path, obj)
    raise TrajectoryError(f"{path}: expected an object or a list")


def load_trajectory(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(t (M,), points (M,3)) from a CSV, JSON or NPZ file; samples without a position are dropped."""
    path = Path(path)
    if not path.is_file():
        raise TrajectoryError(f"{path}: no such file")
    name = path.name.lower()
    try:
        if name.endswith((".csv", ".csv.gz")):
            return _read_csv(path)
        if name.endswith(".json"):
            return _from_json_obj(path, json.loads(path.read_text()))
        if name.endswith(".npz"):
            with np.load(path) as z:
                return _from_mapping(path, {k: z[k] for k in z.files})
    except (OSError, json.JSONDecodeError, ValueError) as e:
        if isinstance(e, TrajectoryError):
            raise
        raise TrajectoryError(f"{path}: cannot read: {e}") from None
    raise TrajectoryError(f"{path}: unknown trajectory format (use .csv, .csv.gz, .json or .npz)")
