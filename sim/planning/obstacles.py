"""Obstacle geometry: signed distances (m) from a point to vertical cylinders, boxes and spheres.

World frame W (x North, y West, z Up).  A signed distance is positive outside
the solid, negative inside; the vehicle (a sphere of radius R) clears an
obstacle when ``sdf(centre) - R >= 0``.  Obstacles are packed into a float
array, one row each, so the compiled cost kernel (`kernel.py`) and the numpy
check on the dense samples (`report.py`) read the same numbers.

Row layout (ROW_LEN columns):
``[type, cx, cy, cz, p1, p2, p3, cos(yaw), sin(yaw)]``
* cylinder (type 0): axis through (cx, cy), radius p1, from z = p2 to z = p3
  (if either is infinite the cylinder is unbounded in height); cz unused.
* box (type 1): centre (cx, cy, cz), half sizes p1, p2, p3 along its own axes,
  rotated by yaw about z.
* sphere (type 2): centre (cx, cy, cz), radius p1.
"""
from __future__ import annotations

import math

import numpy as np

CYLINDER, BOX, SPHERE = 0, 1, 2
ROW_LEN = 9


def cylinder_row(cx: float, cy: float, radius: float, z_lo: float = -math.inf, z_hi: float = math.inf) -> np.ndarray:
    return np.array([CYLINDER, cx, cy, 0.0, radius, z_lo, z_hi, 1.0, 0.0])


def box_row(center: tuple[float, float, float], size: tuple[float, float, float], yaw_rad: float = 0.0) -> np.ndarray:
    return np.array([BOX, *center, size[0] / 2.0, size[1] / 2.0, size[2] / 2.0, math.cos(yaw_rad), math.sin(yaw_rad)])


def sphere_row(center: tuple[float, float, float], radius: float) -> np.ndarray:
    return np.array([SPHERE, *center, radius, 0.0, 0.0, 1.0, 0.0])


def signed_distance(row: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Signed distance (m) from points p (..., 3) to the obstacle of one packed row (vectorised numpy)."""
    p = np.asarray(p, dtype=float)
    kind = int(row[0])
    dx = p[..., 0] - row[1]
    dy = p[..., 1] - row[2]
    if kind == CYLINDER:
        qr = np.hypot(dx, dy) - row[4]
        if not (math.isfinite(row[5]) and math.isfinite(row[6])):
            return qr  # unbounded in height (the kernel does the same)
        qz = np.abs(p[..., 2] - 0.5 * (row[5] + row[6])) - 0.5 * (row[6] - row[5])
        out = np.maximum(qr, 0.0) ** 2 + np.maximum(qz, 0.0) ** 2
        return np.sqrt(out) + np.minimum(np.maximum(qr, qz), 0.0)
    if kind == BOX:
        c, s = row[7], row[8]
        lx = c * dx + s * dy  # point in the box's own axes
        ly = -s * dx + c * dy
        q = np.stack([np.abs(lx) - row[4], np.abs(ly) - row[5], np.abs(p[..., 2] - row[3]) - row[6]], axis=-1)
        return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)
    if kind == SPHERE:
        return np.sqrt(dx**2 + dy**2 + (p[..., 2] - row[3]) ** 2) - row[4]
    raise ValueError(f"unknown obstacle type code {kind}")


def describe(row: np.ndarray) -> str:
    """Short human-readable name of a packed obstacle, for reports."""
    kind = int(row[0])
    if kind == CYLINDER:
        return f"cylinder at ({row[1]:.2f}, {row[2]:.2f}) r={row[4]:.2f} m"
    if kind == BOX:
        return f"box at ({row[1]:.2f}, {row[2]:.2f}, {row[3]:.2f}) {2 * row[4]:.2f}x{2 * row[5]:.2f}x{2 * row[6]:.2f} m"
    return f"sphere at ({row[1]:.2f}, {row[2]:.2f}, {row[3]:.2f}) r={row[4]:.2f} m"
