"""Vectorised attitude helpers (numpy twins of `sim.rotation`, same conventions; model.md).

Euler angles (phi roll, theta pitch, psi yaw), body-to-world R = B^T with
B = R_x(phi) R_y(theta) R_z(psi).  Arrays of n samples give (n, 3, 3) matrices.
"""
from __future__ import annotations

import numpy as np


def rotmat(phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """Body-to-world rotation matrices (n, 3, 3)."""
    cph, sph = np.cos(phi), np.sin(phi)
    cth, sth = np.cos(theta), np.sin(theta)
    cps, sps = np.cos(psi), np.sin(psi)
    R = np.empty(np.shape(phi) + (3, 3))
    R[..., 0, 0] = cth * cps
    R[..., 1, 0] = cth * sps
    R[..., 2, 0] = -sth
    R[..., 0, 1] = sph * sth * cps - cph * sps
    R[..., 1, 1] = sph * sth * sps + cph * cps
    R[..., 2, 1] = sph * cth
    R[..., 0, 2] = cph * sth * cps + sph * sps
    R[..., 1, 2] = cph * sth * sps - sph * cps
    R[..., 2, 2] = cph * cth
    return R


def world_to_body(R: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R^T v for (n, 3, 3) R and (n, 3) v."""
    return np.einsum("nji,nj->ni", R, v)


def body_rates(ang: np.ndarray, ang_rate: np.ndarray) -> np.ndarray:
    """Body rates (p, q, r) from Euler angles (n, 3) and their rates (n, 3) (inverse of model.md's kinematics)."""
    phi, theta = ang[:, 0], ang[:, 1]
    dphi, dth, dpsi = ang_rate[:, 0], ang_rate[:, 1], ang_rate[:, 2]
    sph, cph = np.sin(phi), np.cos(phi)
    sth, cth = np.sin(theta), np.cos(theta)
    p = dphi - dpsi * sth
    q = dth * cph + dpsi * sph * cth
    r = -dth * sph + dpsi * cph * cth
    return np.column_stack([p, q, r])
