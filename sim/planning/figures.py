"""Figures of a planned mission (PNG, matplotlib Agg): ground track, position/velocity, attitude/thrust, 3D view.

Top views put x (North) to the right and y (West) up, i.e. the W frame seen
from above (z towards the reader).  Obstacles are drawn solid, their safe zone
(inflated by the vehicle radius) dashed.  Times are manoeuvre times (the hover
before the start is not shown).
"""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402 - after selecting the backend
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Polygon, Rectangle  # noqa: E402

from .mission import PlanResult  # noqa: E402
from .obstacles import BOX, CYLINDER  # noqa: E402

_DPI = 120
_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple")


def _box_corners(row: np.ndarray, grow: float) -> np.ndarray:
    hx, hy = row[4] + grow, row[5] + grow
    c, s = row[7], row[8]
    local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
    rot = np.array([[c, -s], [s, c]])
    return local @ rot.T + row[1:3]


def _draw_obstacles(ax, result: PlanResult) -> None:
    pb = result.plans[0].problem
    for row in pb.obstacles:
        kind = int(row[0])
        if kind == BOX:
            ax.add_patch(Polygon(_box_corners(row, 0.0), closed=True, color="0.4", alpha=0.8))
            # the safe zone of a box is a rounded box; its corners are drawn square (conservative outline)
            safe = _box_corners(row, pb.radius_m + pb.clearance_margin_m)
            ax.add_patch(Polygon(safe, closed=True, fill=False, ls="--", color="tab:red"))
        else:
            r = row[4]
            ax.add_patch(Circle((row[1], row[2]), r, color="0.4", alpha=0.8))
            safe = r + pb.radius_m + pb.clearance_margin_m
            ax.add_patch(Circle((row[1], row[2]), safe, fill=False, ls="--", color="tab:red"))
    (x0, x1), (y0, y1) = pb.bounds[0], pb.bounds[1]
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, color="k", lw=1.0))


def ground_track(result: PlanResult, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 5))
    _draw_obstacles(ax, result)
    for i, p in enumerate(result.plans):
        c = _COLORS[i % len(_COLORS)]
        pos = p.reference.position
        ax.plot(pos[:, 0], pos[:, 1], color=c, lw=2, label=f"{p.problem.name}")
        ax.plot(*pos[0, :2], "o", color=c)
        ax.plot(*pos[-1, :2], "x", color=c, ms=9)
    ax.plot([], [], ls="--", color="tab:red", label="safe zone (obstacle + vehicle radius + margin)")
    ax.set_aspect("equal")
    ax.set_xlabel("x (North), m")
    ax.set_ylabel("y (West), m")
    r = result.report
    ax.set_title(f"{result.mission.name}: min clearance {r['min_clearance_m']:.3f} m, "
                 f"{'feasible' if r['feasible'] else 'INFEASIBLE'}")
    ax.legend(loc="lower left", fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def position_velocity(result: PlanResult, path: Path) -> Path:
    fig, axs = plt.subplots(3, 2, figsize=(10, 7), sharex=True)
    for i, p in enumerate(result.plans):
        ref = p.reference
        c = _COLORS[i % len(_COLORS)]
        for ax_i, name in enumerate("xyz"):
            axs[ax_i, 0].plot(ref.t, ref.position[:, ax_i], color=c, label=p.problem.name)
            axs[ax_i, 1].plot(ref.t, ref.velocity[:, ax_i], color=c)
            axs[ax_i, 0].set_ylabel(f"{name}, m")
            axs[ax_i, 1].set_ylabel(f"v{name}, m/s")
    for ax in axs.flat:
        ax.grid(alpha=0.3)
    axs[-1, 0].set_xlabel("time, s")
    axs[-1, 1].set_xlabel("time, s")
    axs[0, 0].legend(fontsize=8)
    fig.suptitle(f"{result.mission.name}: position and velocity (W frame)")
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def attitude_thrust(result: PlanResult, path: Path) -> Path:
    fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    lim = result.report["tilt_limit_deg"]
    pb = result.plans[0].problem
    for i, p in enumerate(result.plans):
        ref = p.reference
        c = _COLORS[i % len(_COLORS)]
        axs[0].plot(ref.t, np.degrees(ref.attitude[:, 0]), color=c, label=p.problem.name)
        axs[1].plot(ref.t, np.degrees(ref.attitude[:, 1]), color=c)
        axs[2].plot(ref.t, ref.thrust, color=c)
    t_end = max(p.reference.t[-1] for p in result.plans)
    for ax in axs[:2]:
        ax.axhline(lim, color="tab:red", ls="--", lw=1)
        ax.axhline(-lim, color="tab:red", ls="--", lw=1)
    axs[2].axhline(pb.thrust_max_n, color="tab:red", ls="--", lw=1, label="limits")
    axs[2].axhline(pb.thrust_min_n, color="tab:red", ls="--", lw=1)
    axs[2].axhline(pb.mass_kg * pb.gravity_m_s2, color="0.5", ls=":", lw=1, label="hover m g")
    axs[0].set_ylabel("roll phi, deg")
    axs[1].set_ylabel("pitch theta, deg")
    axs[2].set_ylabel("thrust u1, N")
    axs[2].set_xlabel("time, s")
    axs[2].set_xlim(0, t_end)
    axs[0].legend(fontsize=8)
    axs[2].legend(fontsize=8)
    for ax in axs:
        ax.grid(alpha=0.3)
    fig.suptitle(f"{result.mission.name}: attitude (limit +-{lim:g} deg) and total thrust")
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def view_3d(result: PlanResult, path: Path) -> Path:
    fig = plt.figure(figsize=(8, 6))
    ax = fig.add_subplot(projection="3d")
    pb = result.plans[0].problem
    zlo, zhi = pb.bounds[2]
    u = np.linspace(0, 2 * math.pi, 40)
    for row in pb.obstacles:
        kind = int(row[0])
        if kind == CYLINDER:
            lo = row[5] if math.isfinite(row[5]) else zlo
            hi = row[6] if math.isfinite(row[6]) else zhi
            zz = np.array([lo, hi])
            for r, alpha in ((row[4], 0.5), (row[4] + pb.radius_m + pb.clearance_margin_m, 0.12)):
                uu, z2 = np.meshgrid(u, zz)
                ax.plot_surface(row[1] + r * np.cos(uu), row[2] + r * np.sin(uu), z2, color="0.4", alpha=alpha)
        elif kind == BOX:
            cr = _box_corners(row, 0.0)
            for zc in (row[3] - row[6], row[3] + row[6]):
                ax.plot(*np.vstack([cr, cr[:1]]).T, zc, color="0.3")
            for c in cr:
                ax.plot([c[0], c[0]], [c[1], c[1]], [row[3] - row[6], row[3] + row[6]], color="0.3")
        else:
            v = np.linspace(0, math.pi, 20)
            uu, vv = np.meshgrid(u, v)
            r = row[4]
            ax.plot_surface(row[1] + r * np.cos(uu) * np.sin(vv), row[2] + r * np.sin(uu) * np.sin(vv),
                            row[3] + r * np.cos(vv), color="0.4", alpha=0.5)
    for i, p in enumerate(result.plans):
        pos = p.reference.position
        c = _COLORS[i % len(_COLORS)]
        ax.plot(pos[:, 0], pos[:, 1], pos[:, 2], color=c, lw=2, label=p.problem.name)
        ax.scatter(*pos[0], color=c, marker="o")
        ax.scatter(*pos[-1], color=c, marker="x")
    ax.set_xlim(*pb.bounds[0])
    ax.set_ylim(*pb.bounds[1])
    ax.set_zlim(*pb.bounds[2])
    ax.set_box_aspect(np.ptp(pb.bounds, axis=1))
    ax.set_xlabel("x (North), m")
    ax.set_ylabel("y (West), m")
    ax.set_zlabel("z (Up), m")
    ax.view_init(elev=25, azim=-130)  # the thesis' view([-130 25])
    ax.legend(fontsize=8)
    ax.set_title(f"{result.mission.name}: 3D view")
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    plt.close(fig)
    return path


def write_all(result: PlanResult, out_dir: str | Path) -> list[Path]:
    """All four figures into out_dir; returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [ground_track(result, out / "ground_track.png"), position_velocity(result, out / "position_velocity.png"),
            attitude_thrust(result, out / "attitude_thrust.png"), view_3d(result, out / "view_3d.png")]
