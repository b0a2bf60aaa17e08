"""Attitude conversions (compiled).  Quaternions are (w, x, y, z), body to world.

Euler angles follow model.md: yaw psi about z, then pitch theta about the new y,
then roll phi about the new x; world-to-body DCM B = R_x(phi) R_y(theta) R_z(psi),
so body-to-world is R = B^T.
"""
import math

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def quat_from_euler(phi, theta, psi):
    """Quaternion (w, x, y, z) of body-to-world for Euler angles (rad)."""
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    q = np.empty(4)
    q[0] = cy * cp * cr + sy * sp * sr
    q[1] = cy * cp * sr - sy * sp * cr
    q[2] = cy * sp * cr + sy * cp * sr
    q[3] = sy * cp * cr - cy * sp * sr
    return q


@njit(cache=True, error_model="numpy")
def rotmat_from_quat(w, x, y, z):
    """Body-to-world rotation matrix R (3x3) of a unit quaternion."""
    R = np.empty((3, 3))
    rotmat_from_quat_into(w, x, y, z, R)
    return R


@njit(cache=True, error_model="numpy")
def rotmat_from_quat_into(w, x, y, z, R):
    """rotmat_from_quat written into R (3, 3)."""
    R[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    R[0, 1] = 2.0 * (x * y - w * z)
    R[0, 2] = 2.0 * (x * z + w * y)
    R[1, 0] = 2.0 * (x * y + w * z)
    R[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    R[1, 2] = 2.0 * (y * z - w * x)
    R[2, 0] = 2.0 * (x * z - w * y)
    R[2, 1] = 2.0 * (y * z + w * x)
    R[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@njit(cache=True, error_model="numpy")
def rotmat_from_euler(phi, theta, psi):
    """Body-to-world R = B^T with B the DCM of model.md."""
    R = np.empty((3, 3))
    rotmat_from_euler_into(phi, theta, psi, R)
    return R


@njit(cache=True, error_model="numpy")
def rotmat_from_euler_into(phi, theta, psi, R):
    """rotmat_from_euler written into R (3, 3)."""
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    # rows of R are the columns of B
    R[0, 0] = cth * cps
    R[1, 0] = cth * sps
    R[2, 0] = -sth
    R[0, 1] = sph * sth * cps - cph * sps
    R[1, 1] = sph * sth * sps + cph * cps
    R[2, 1] = sph * cth
    R[0, 2] = cph * sth * cps + sph * sps
    R[1, 2] = cph * sth * sps - sph * cps
    R[2, 2] = cph * cth


@njit(cache=True, error_model="numpy")
def euler_from_rotmat(R):
    """Exact (phi, theta, psi) of a body-to-world rotation matrix; theta in [-pi/2, pi/2]."""
    s = -R[2, 0]
    if s > 1.0:
        s = 1.0
    elif s < -1.0:
        s = -1.0
    theta = math.asin(s)
    phi = math.atan2(R[2, 1], R[2, 2])
    psi = math.atan2(R[1, 0], R[0, 0])
    return phi, theta, psi


@njit(cache=True, error_model="numpy")
def quat_from_rotmat(R):
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd: from its largest diagonal term)."""
    q = np.empty(4)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q[0], q[1], q[2], q[3] = 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q[0], q[1], q[2], q[3] = (R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q[0], q[1], q[2], q[3] = (R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q[0], q[1], q[2], q[3] = (R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s
    if q[0] < 0:
        q *= -1.0
    return q


@njit(cache=True, error_model="numpy")
def euler_from_quat(w, x, y, z):
    return euler_from_rotmat(rotmat_from_quat(w, x, y, z))


@njit(cache=True, error_model="numpy")
def wrap_angle(a):
    """Wrap to (-pi, pi]; an angle already in range is returned as it is (exactly, and without the
    three transcendental calls: the control tick wraps several angles, nearly always in range)."""
    if -math.pi < a <= math.pi:
        return a
    return math.atan2(math.sin(a), math.cos(a))


@njit(cache=True, error_model="numpy")
def cross(a, b):
    """a x b of two 3-vectors (what `np.cross` computes, term for term, without compiling its shape checks and
    their error messages: about a sixth of the flight loop's first-run compile)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])
