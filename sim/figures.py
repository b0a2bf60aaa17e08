"""Flight figures laid out like the thesis' chapter VI plots (PNG, matplotlib Agg)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sim.recording import Recording  # noqa: E402


def _col(rec, name):
    return rec[name] if name in rec else None


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def ground_track(rec: Recording, path: Path, waypoints_xy=None, title="Ground track") -> Path:
    fig, ax = plt.subplots(figsize=(5.5, 5))
    # plotted as the thesis does: Optitrack-style axes, x East (= -y_W) across, range South (= -x_W) up
    ax.plot(-rec["mocap_y"], -rec["mocap_x"], lw=1, label="Optitrack")
    if "true_x" in rec:
        ax.plot(-rec["true_y"], -rec["true_x"], lw=0.8, alpha=0.7, label="true")
    if waypoints_xy is not None and len(waypoints_xy):
        w = np.asarray(waypoints_xy)
        ax.plot(-w[:, 1], -w[:, 0], "k--o", ms=4, lw=1, label="commanded")
    ax.set_xlabel("deflection: x_optitrack = -y (m)")
    ax.set_ylabel("range: z_optitrack = -x (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    return _save(fig, path)


def flight_figures(rec: Recording, out: Path, waypoints_xy=None, prefix: str = "") -> list[Path]:
    """Ground track, positions, height, Euler angles, rates, accelerations and PWM; returns the files."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t = rec["t"]
    files = [ground_track(rec, out / f"{prefix}ground_track.png", waypoints_xy)]

    fig, axs = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for ax, k in zip(axs, ("x", "y")):
        ax.plot(t, rec[f"mocap_{k}"], lw=1, label=f"Optitrack {k}")
        if f"cmd_{k}" in rec:
            ax.plot(t, rec[f"cmd_{k}"], "k--", lw=1, label=f"{k} command")
        if f"true_{k}" in rec:
            ax.plot(t, rec[f"true_{k}"], lw=0.8, alpha=0.6, label=f"true {k}")
        ax.set_ylabel(f"{k} (m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    axs[-1].set_xlabel("time (s)")
    files.append(_save(fig, out / f"{prefix}position.png"))

    fig, ax = plt.subplots(figsize=(8, 3.8))
    ax.plot(t, rec["sonar"], lw=1, label="sonar")
    ax.plot(t, rec["mocap_z"], lw=1, label="Optitrack height")
    for name, style, lab in (("cmd_z", "k--", "height command"), ("cmd_z_sigmoid", "k:", "after sigmoid"),
                             ("true_z", "-", "true")):
        if name in rec:
            ax.plot(t, rec[name], style, lw=0.9, label=lab, alpha=0.8 if name == "true_z" else 1)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("height (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    files.append(_save(fig, out / f"{prefix}height.png"))

    fig, axs = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, (est, cmd, tru, mc, lab) in zip(axs, (("est_roll", "cmd_roll", "true_roll", "mocap_roll", "roll"),
                                                   ("est_pitch", "cmd_pitch", "true_pitch", "mocap_pitch", "pitch"),
                                                   (None, "cmd_yaw", "true_yaw", "mocap_yaw", "heading"))):
        for name, style, l in ((est, "-", "onboard estimate"), (mc, "-", "Optitrack"), (cmd, "k--", "command"),
                               (tru, "-", "true")):
            if name and name in rec:
                ax.plot(t, np.degrees(rec[name]), style, lw=0.9, label=l)
        if lab == "heading" and "mag_heading" in rec:
            ax.plot(t, np.degrees(rec["mag_heading"]), lw=0.6, alpha=0.6, label="magnetometer")
        ax.set_ylabel(f"{lab} (deg)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    axs[-1].set_xlabel("time (s)")
    files.append(_save(fig, out / f"{prefix}euler_angles.png"))

    fig, axs = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for k, lab in (("x", "p"), ("y", "q"), ("z", "r")):
        axs[0].plot(t, np.degrees(rec[f"gyro_{k}"]), lw=0.7, label=f"gyro {k} ({lab})")
        axs[1].plot(t, rec[f"acc_{k}"], lw=0.7, label=f"accel {k}")
    axs[0].set_ylabel("rate (deg/s)")
    axs[1].set_ylabel("specific force (m/s^2)")
    for ax in axs:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axs[-1].set_xlabel("time (s)")
    files.append(_save(fig, out / f"{prefix}rates_accelerations.png"))

    fig, ax = plt.subplots(figsize=(8, 3.8))
    for i, lab in enumerate(("rear", "front", "left", "right"), start=1):
        ax.plot(t, rec[f"pwm{i}"], lw=0.6, label=f"rotor {i} ({lab})")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("PWM duty")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=4)
    files.append(_save(fig, out / f"{prefix}pwm.png"))
    return files
