"""The 3D view's DOP layer: PDOP, HDOP or VDOP isolines and bands, or the visible-camera count, at a chosen
height over the lab (sim/dop's pseudorange DOP, dop.md), with the legend's colour scale.

The grids and isolines are analysis, not control: they are computed in a worker process (never in the
process's control-loop threads, whose ticks they would delay through the GIL), once per (height, FOV
on/off), and kept in a bounded cache, so moving the slider back and forth costs nothing.
"""
from __future__ import annotations

import collections
import concurrent.futures as cf
import multiprocessing
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import Field

from sim.config import CONFIG_DIR, _Strict, load

LAYERS = ("PDOP", "HDOP", "VDOP", "visible cameras")
DOP_FIELDS = {"PDOP": "pdop", "HDOP": "hdop", "VDOP": "vdop"}
PARENT_CHECK_S = 1.0     # the worker notices its server has gone within this long


class DopLayerConfig(_Strict):
    grid_spacing_m: float = Field(gt=0, le=1)
    default_layer: str
    default_height_m: float
    height_range_m: tuple[float, float]
    height_step_m: float = Field(gt=0)
    cache_heights: int = Field(ge=1, le=1000)
    dop_levels: list[float] = Field(min_length=1)
    dop_colors: list[str]
    untracked_color: str
    count_colors: list[str] = Field(min_length=2)
    point_size_m: float = Field(gt=0)
    isoline_thickness: float = Field(gt=0)

    def model_post_init(self, _ctx) -> None:
        if len(self.dop_colors) != len(self.dop_levels) + 1:
            raise ValueError(f"dop_colors: one colour per band, {len(self.dop_levels) + 1} for "
                             f"{len(self.dop_levels)} levels (got {len(self.dop_colors)})")
        if self.default_layer not in LAYERS:
            raise ValueError(f"default_layer: one of {', '.join(LAYERS)} (got {self.default_layer!r})")


def load_layer_config(path: str | Path | None = None) -> DopLayerConfig:
    return load(DopLayerConfig, path or CONFIG_DIR / "console" / "dop_layer.yaml")


def rgb(hex_color: str) -> tuple[int, int, int]:
    h = hex_color.lstrip("#")
    return tuple(int(h[i:i + 2], 16) for i in (0, 2, 4))


@dataclass(frozen=True)
class LayerGrids:
    """Every layer at one height: axes x (nx,), y (ny,) in W (m); pdop/hdop/vdop (ny, nx), NaN where fewer
    than 3 cameras see the point; count (ny, nx) visible cameras; isolines {field: [(n, 2, 2) per level]}."""

    height_m: float
    ideal: bool
    x: np.ndarray
    y: np.ndarray
    pdop: np.ndarray
    hdop: np.ndarray
    vdop: np.ndarray
    count: np.ndarray
    isolines: dict

    def values(self, layer: str) -> np.ndarray:
        return self.count if layer not in DOP_FIELDS else getattr(self, DOP_FIELDS[layer])


def compute(camera_file: str | None, bounds: tuple, height_m: float, ideal: bool, cfg: DopLayerConfig) -> LayerGrids:
    """The layers at one height (runs in the worker). bounds: ((x0, x1), (y0, y1)) in W, m."""
    from sim.dop.cameras import CameraArray
    from sim.dop.config import load_camera_file
    from sim.dop.maps import axis, dop_map

    cams = CameraArray.from_config(load_camera_file(camera_file))
    xs, ys = axis(*bounds[0], cfg.grid_spacing_m), axis(*bounds[1], cfg.grid_spacing_m)
    res = dop_map(cams, xs, ys, height_m, ideal=ideal).result
    iso = {}
    for f in DOP_FIELDS.values():
        v = getattr(res, f)
        filled = np.where(np.isfinite(v), v, 10 * cfg.dop_levels[-1])   # untracked lies beyond every level
        iso[f] = [contour_segments(xs, ys, filled, level) for level in cfg.dop_levels]
    return LayerGrids(float(height_m), bool(ideal), xs, ys, np.asarray(res.pdop, float), np.asarray(res.hdop, float),
                      np.asarray(res.vdop, float), np.asarray(res.count, int), iso)


def contour_segments(xs, ys, values, level) -> np.ndarray:
    """Isoline segments (n, 2, 2) of a gridded field (ny, nx) by marching squares (matplotlib)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure()
    try:
        cs = plt.contour(xs, ys, values, levels=[level])
        segs = []
        for path in cs.allsegs[0]:
            if len(path) >= 2:
                segs.extend(zip(path[:-1], path[1:]))
        return np.array(segs, float).reshape(-1, 2, 2)
    finally:
        plt.close(fig)


def colors_for(layer: str, values: np.ndarray, cfg: DopLayerConfig) -> np.ndarray:
    """(n, 3) uint8 colours of the legend's scale for these values of `layer`."""
    v = np.asarray(values, float).ravel()
    if layer in DOP_FIELDS:
        palette = np.array([rgb(c) for c in cfg.dop_colors] + [rgb(cfg.untracked_color)], np.uint8)
        band = np.searchsorted(np.asarray(cfg.dop_levels), v, side="right")
        band[~np.isfinite(v)] = len(cfg.dop_colors)
        return palette[band]
    palette = np.array([rgb(c) for c in cfg.count_colors], np.uint8)
    return palette[np.clip(v.astype(int), 0, len(palette) - 1)]


def legend(layer: str, cfg: DopLayerConfig) -> list[tuple[str, str]]:
    """[(hex colour, what it means)] of the layer's colour scale, best first."""
    if layer in DOP_FIELDS:
        lv = cfg.dop_levels
        out = [(cfg.dop_colors[0], f"{layer} < {lv[0]:g}")]
        out += [(cfg.dop_colors[i + 1], f"{lv[i]:g} to {lv[i + 1]:g}") for i in range(len(lv) - 1)]
        out += [(cfg.dop_colors[-1], f"> {lv[-1]:g}"), (cfg.untracked_color, "untracked (< 3 cameras)")]
        return out
    n = len(cfg.count_colors)
    return [(cfg.count_colors[k], f"{k}{'+' if k == n - 1 else ''} camera{'s' if k != 1 else ''}")
            for k in range(n - 1, -1, -1)]


def legend_html(layer: str, cfg: DopLayerConfig) -> str:
    """The legend as HTML (a swatch and its meaning per line) for viser's GUI.

    HTML, not an image: viser's client shows a panel image through a blob URL that it revokes when the image
    unmounts, and the panel (minimized at start) unmounted it before it loaded, so every page that opened the
    3D view logged "Failed to load resource: net::ERR_FILE_NOT_FOUND" for a blob."""
    from html import escape

    title = escape(layer + (" (dimensionless)" if layer in DOP_FIELDS else ""))
    rows = "".join(f'<div><span style="display:inline-block;width:1.4em;height:0.9em;margin-right:0.5em;'
                   f'vertical-align:middle;border:1px solid #333;background:{escape(c)}"></span>{escape(t)}</div>'
                   for c, t in legend(layer, cfg))
    return f'<div style="font-size:0.8em;line-height:1.5"><b>{title}</b>{rows}</div>'


def _exit_with_parent(parent_pid: int) -> None:
    """Worker initializer: end when the server does, not at Ctrl-C before it.  A server stopped by a signal
    never shuts its pool down (uvicorn re-raises SIGTERM after its own shutdown), and an orphaned worker would
    stay."""
    import os

    from backend.workers import ignore_interrupt
    ignore_interrupt()

    def watch():
        while os.getppid() == parent_pid:
            time.sleep(PARENT_CHECK_S)
        os._exit(0)
    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


class DopLayers:
    """Layers computed in a worker process and cached per (height, ideal): `get` never blocks."""

    def __init__(self, bounds: tuple, cfg: DopLayerConfig | None = None, camera_file: str | None = None):
        self.bounds = tuple(tuple(map(float, b)) for b in bounds)
        self.cfg = cfg or load_layer_config()
        self.camera_file = camera_file
        self._cache: collections.OrderedDict[tuple, cf.Future] = collections.OrderedDict()
        self._lock = threading.Lock()
        self._pool: cf.ProcessPoolExecutor | None = None

    def key(self, height_m: float, ideal: bool) -> tuple:
        return (round(float(height_m), 3), bool(ideal))

    def get(self, height_m: float, ideal: bool = False) -> cf.Future:
        """The future of the layers at this height (computed once; a failed one is computed again)."""
        k = self.key(height_m, ideal)
        with self._lock:
            fut = self._cache.get(k)
            if fut is not None and not (fut.done() and fut.exception() is not None):
                self._cache.move_to_end(k)
                return fut
            if self._pool is None:
                # spawn: a fork would copy the server's threads' locks mid-use
                self._pool = cf.ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                                                    initializer=_exit_with_parent, initargs=(os.getpid(),))
            fut = self._pool.submit(compute, self.camera_file, self.bounds, k[0], k[1], self.cfg)
            self._cache[k] = fut
            while len(self._cache) > self.cfg.cache_heights:
                self._cache.popitem(last=False)
            return fut

    def close(self) -> None:
        with self._lock:
            if self._pool is not None:
                self._pool.shutdown(wait=False, cancel_futures=True)
                self._pool = None
