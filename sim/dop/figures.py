"""Figures like the thesis' Fig. 36-47: DOP isoline maps, visible-camera maps, DOP along a path.

matplotlib with the Agg backend (files only, no display).  Plan views use W:
x (North) to the right, y (West) up, metres; the flyable zone is the dashed
rectangle, cameras are red dots (numbered), the aim point a cross.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import patheffects  # noqa: E402
from matplotlib.colors import BoundaryNorm  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from sim.dop.cameras import CameraArray  # noqa: E402
from sim.dop.config import CameraFileConfig  # noqa: E402
from sim.dop.maps import DopMap, TrajectoryDop  # noqa: E402

_MAX_LABELS = 12   # more camera spots than this: dots only, labels would overlap
_MARGIN_M = 0.3    # plot margin around the room, m
QUANTITY_LABEL = {"gdop": "GDOP", "pdop": "PDOP", "hdop": "HDOP", "vdop": "VDOP"}


def _value_label(quantity: str, model: str) -> str:
    if model == "bearing":
        return {"pdop": "sigma_3D", "gdop": "sigma_3D", "hdop": "sigma_H", "vdop": "sigma_V"}[quantity] + " (mm)"
    return QUANTITY_LABEL[quantity]


def _scale(model: str) -> float:
    """Bearing results are metres; draw them in millimetres."""
    return 1e3 if model == "bearing" else 1.0


def _grid_shape(n: int) -> tuple[int, int]:
    cols = 1 if n == 1 else 2
    return (n + cols - 1) // cols, cols


def _decorate(ax, cfg: CameraFileConfig, cams: CameraArray):
    z = cfg.flyable_zone
    ax.add_patch(Rectangle((z.x_m[0], z.y_m[0]), z.x_m[1] - z.x_m[0], z.y_m[1] - z.y_m[0],
                           fill=False, ls="--", lw=1.2, ec="k"))
    ax.plot(cams.positions[:, 0], cams.positions[:, 1], "o", color="red", ms=5, mec="k", mew=0.5, zorder=5)
    spots = {}
    for name, p in zip(cams.names, cams.positions):
        spots.setdefault((round(p[0], 2), round(p[1], 2)), str(name))  # doubled cameras share a spot: label once
    if len(spots) <= _MAX_LABELS:
        for (x, y), name in spots.items():
            ax.annotate(name, (x, y), textcoords="offset points", xytext=(3, 3), fontsize=7, zorder=6,
                        path_effects=[patheffects.withStroke(linewidth=2, foreground="white")])
    if cfg.default_aim_point_m is not None:
        a = cfg.default_aim_point_m
        ax.plot(a[0], a[1], "x", color="k", ms=7)
    # a margin so cameras on the walls stay visible
    ax.set_xlim(cfg.room.x_m[0] - _MARGIN_M, cfg.room.x_m[1] + _MARGIN_M)
    ax.set_ylim(cfg.room.y_m[0] - _MARGIN_M, cfg.room.y_m[1] + _MARGIN_M)
    ax.add_patch(Rectangle((cfg.room.x_m[0], cfg.room.y_m[0]), cfg.room.x_m[1] - cfg.room.x_m[0],
                           cfg.room.y_m[1] - cfg.room.y_m[0], fill=False, lw=1.0, ec="0.3"))
    ax.set_aspect("equal")
    ax.set_xlabel("x (North), m")
    ax.set_ylabel("y (West), m")


def plot_dop_maps(maps: list[DopMap], quantity: str, cams: CameraArray, cfg: CameraFileConfig,
                  levels, path: str | Path, title: str, dpi: int = 110) -> Path:
    """One panel per height: filled isolines of `quantity` (gdop/pdop/hdop/vdop), untracked in grey."""
    model = maps[0].result.model
    scale = _scale(model)
    levels = sorted(levels)
    rows, cols = _grid_shape(len(maps))
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 4.9 * rows), squeeze=False)
    cmap = plt.get_cmap("viridis").with_extremes(over="#fde725", under="#2b0a3d")
    norm = BoundaryNorm(levels, cmap.N, extend="both")
    mappable = None
    for ax, mp in zip(axes.flat, maps):
        v = getattr(mp.result, quantity) * scale
        ax.set_facecolor("0.82")  # untracked (NaN) shows the background
        mappable = ax.contourf(mp.x, mp.y, v, levels=levels, cmap=cmap, norm=norm, extend="both")
        cs = ax.contour(mp.x, mp.y, v, levels=levels, colors="k", linewidths=0.6)
        ax.clabel(cs, fontsize=7, fmt="%g")
        _decorate(ax, cfg, cams)
        ax.set_title(f"z = {mp.height_m:g} m")
    for ax in list(axes.flat)[len(maps):]:
        ax.set_visible(False)
    fig.colorbar(mappable, ax=axes, shrink=0.8, label=_value_label(quantity, model))
    fig.suptitle(title + ("" if model == "pseudorange" else f"  [{model} model]"))
    return _save(fig, path, dpi)


def plot_count_maps(maps: list[DopMap], cams: CameraArray, cfg: CameraFileConfig, path: str | Path,
                    title: str, min_cameras: int = 3, dpi: int = 110) -> Path:
    """One panel per height: number of cameras that see each point; the min_cameras isoline in bold."""
    rows, cols = _grid_shape(len(maps))
    fig, axes = plt.subplots(rows, cols, figsize=(5.2 * cols, 4.9 * rows), squeeze=False)
    top = max(int(max(mp.result.count.max() for mp in maps)), min_cameras)
    levels = np.arange(-0.5, top + 1.0, 1.0)
    cmap = plt.get_cmap("magma", len(levels) - 1)
    mappable = None
    for ax, mp in zip(axes.flat, maps):
        c = mp.result.count.astype(float)
        mappable = ax.contourf(mp.x, mp.y, c, levels=levels, cmap=cmap)
        ax.contour(mp.x, mp.y, c, levels=[min_cameras - 0.5], colors="cyan", linewidths=1.8)
        _decorate(ax, cfg, cams)
        ax.set_title(f"z = {mp.height_m:g} m")
    for ax in list(axes.flat)[len(maps):]:
        ax.set_visible(False)
    cb = fig.colorbar(mappable, ax=axes, shrink=0.8, label="visible cameras", ticks=np.arange(0, top + 1))
    cb.ax.tick_params(labelsize=7)
    fig.suptitle(f"{title}  (cyan: {min_cameras} cameras)")
    return _save(fig, path, dpi)


def plot_trajectory_dop(tracks: dict[str, TrajectoryDop], path: str | Path, title: str, dpi: int = 110) -> Path:
    """HDOP, VDOP, VDOP/HDOP and height against time for one or more paths (thesis Fig. 40/43/47)."""
    model = next(iter(tracks.values())).result.model
    scale = _scale(model)
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    for name, tr in tracks.items():
        r = tr.result
        axes[0].plot(tr.t, r.hdop * scale, label=name)
        axes[1].plot(tr.t, r.vdop * scale, label=name)
        axes[2].plot(tr.t, r.ratio, label=name)
        axes[3].plot(tr.t, tr.points[:, 2], label=name)
        lost = ~r.tracked
        if lost.any():
            axes[3].plot(tr.t[lost], tr.points[lost, 2], "x", color="red", ms=3)
    axes[0].set_ylabel(_value_label("hdop", model))
    axes[1].set_ylabel(_value_label("vdop", model))
    axes[2].set_ylabel("VDOP / HDOP")
    axes[3].set_ylabel("height z, m\n(red x: untracked)")
    axes[3].set_xlabel("time, s")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    fig.suptitle(title + ("" if model == "pseudorange" else f"  [{model} model]"))
    fig.tight_layout()
    return _save(fig, path, dpi)


def plot_paths(paths: dict[str, np.ndarray], cams: CameraArray, cfg: CameraFileConfig, path: str | Path,
               title: str, obstacle=None, dpi: int = 110) -> Path:
    """Plan view and x-z side view of paths (dict name -> (M,3)), with the obstacle circle if given (centre, radius)."""
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.8))
    for name, p in paths.items():
        ax0.plot(p[:, 0], p[:, 1], label=name)
        ax1.plot(p[:, 0], p[:, 2], label=name)
    if obstacle is not None:
        (cx, cy, cz), r = obstacle
        for ax, (a, b) in ((ax0, (cx, cy)), (ax1, (cx, cz))):
            ax.add_patch(plt.Circle((a, b), r, color="0.5", alpha=0.5))
    _decorate(ax0, cfg, cams)
    ax0.legend(fontsize=8)
    ax1.plot(cams.positions[:, 0], cams.positions[:, 2], "o", color="red", ms=5, mec="k", mew=0.5)
    ax1.axhline(cfg.room.ceiling_m, color="k", lw=0.8)
    ax1.set_xlim(cfg.room.x_m[0] - _MARGIN_M, cfg.room.x_m[1] + _MARGIN_M)
    ax1.set_ylim(0, cfg.room.ceiling_m + 0.2)
    ax1.set_aspect("equal")
    ax1.set_xlabel("x (North), m")
    ax1.set_ylabel("z (Up), m")
    ax1.set_title("side view (cameras at all y)")
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path, dpi)


def _save(fig, path, dpi) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
