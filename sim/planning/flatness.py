"""Differential flatness of the quadrotor: acceleration (and heading) -> attitude and total thrust (eq. 48-50).

World frame W: x North, y West, z Up, gravity g along -z.  Euler angles are
Z-Y-X (yaw psi, pitch theta, roll phi), R = Rz(psi) Ry(theta) Rx(phi); the
thrust acts along the body z axis b3 = R e3, so

    m (a + g e3) = u1 b3,   b3 = Rz(psi) [sin(theta) cos(phi), -sin(phi), cos(theta) cos(phi)].

In the heading frame (a_f, a_l) = Rz(-psi) (a_x, a_y):
    theta = atan2(a_f, a_z + g)                       (positive pitch: nose down, accelerates along +x)
    phi   = asin(-a_l / |a + g e3|)                   (positive roll: right side down, accelerates along -y)
    u1    = m |a + g e3|                              (total thrust, N)
which with psi = 0 is the thesis' eq. 50.  Singular at a_z = -g (free fall):
the planner keeps u1 above a positive minimum.
"""
from __future__ import annotations

import numpy as np


def specific_thrust(acc: np.ndarray, g: float) -> np.ndarray:
    """Thrust vector per unit mass, a + g e3 (m/s^2), for acc (..., 3)."""
    acc = np.asarray(acc, dtype=float)
    out = acc.copy()
    out[..., 2] += g
    return out


def attitude_thrust(acc: np.ndarray, heading_rad: float | np.ndarray, g: float, mass_kg: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Roll phi, pitch theta (rad) and total thrust u1 (N) that produce acceleration acc (..., 3)."""
    f = specific_thrust(acc, g)
    c = np.cos(heading_rad)
    s = np.sin(heading_rad)
    fwd = c * f[..., 0] + s * f[..., 1]
    left = -s * f[..., 0] + c * f[..., 1]
    norm = np.linalg.norm(f, axis=-1)
    theta = np.arctan2(fwd, f[..., 2])
    phi = np.arcsin(np.clip(-left / np.where(norm > 0, norm, 1.0), -1.0, 1.0))
    return phi, theta, mass_kg * norm


def thrust_direction(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Body z axis b3 in W for Z-Y-X Euler angles (..., 3); the inverse check of `attitude_thrust`."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    return np.stack([cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr], axis=-1)


def tilt_from_vertical(roll: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """Angle between the thrust axis and the vertical (rad): acos(cos(roll) cos(pitch))."""
    return np.arccos(np.clip(np.cos(roll) * np.cos(pitch), -1.0, 1.0))
