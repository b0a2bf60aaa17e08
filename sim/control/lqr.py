"""LQR design of the inner roll/pitch loops on the linearized per-axis models (model.md III.I).

State x = [angle error e, angle rate, actuator state v, integral of e], input the
channel's command increment u (vehicle's command unit):

    e'' = b v,   v' = omega (u - v),   s' = e,    b = G / J

G is the airframe's channel gain (moment per unit channel, `Airframe.channel_gain`,
linearized at hover) and omega the mean motor bandwidth.  For the Qball-X4,
G = 2 K l: a roll increment u raises rotor 3 and lowers rotor 4 by u each
(model.md eq. 34), so the moment is K l (v3 - v4) = 2 K l v.  (model.md writes
K l / J, i.e. per rotor; with the mixer as given, the channel sees twice that.)  The control law is u = -k . x, k from the continuous
algebraic Riccati equation with Q = diag(q) and R = r.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.linalg import solve_continuous_are

from sim.config import VehicleConfig


def attitude_model(vehicle: VehicleConfig, axis: str) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the roll or pitch channel."""
    j, ch = {"roll": (vehicle.jxx_kgm2, 1), "pitch": (vehicle.jyy_kgm2, 2)}[axis]
    af = vehicle.airframe
    w = af.mean_bandwidth_rad_s
    b = af.channel_gain[ch, ch] / j
    A = np.array([[0.0, 1.0, 0.0, 0.0],
                  [0.0, 0.0, b, 0.0],
                  [0.0, 0.0, -w, 0.0],
                  [1.0, 0.0, 0.0, 0.0]])
    B = np.array([[0.0], [0.0], [w], [0.0]])
    return A, B


def lqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Continuous-time LQR gain K (u = -K x)."""
    mats = [np.ascontiguousarray(M, dtype=float) for M in (A, B, Q, R)]
    return _lqr_of(*((M.shape, M.tobytes()) for M in mats)).copy()


@lru_cache(maxsize=256)
def _lqr_of(*mats) -> np.ndarray:
    """The gain for matrices given as (shape, bytes): a campaign builds thousands of vehicles from a few designs."""
    A, B, Q, R = (np.frombuffer(b).reshape(shape) for shape, b in mats)
    P = solve_continuous_are(A, B, Q, R)
    return np.linalg.solve(R, B.T @ P)


def attitude_lqr_gain(vehicle: VehicleConfig, axis: str, q, r: float) -> np.ndarray:
    """The four gains [k_angle, k_rate, k_actuator, k_integral] of one inner loop."""
    A, B = attitude_model(vehicle, axis)
    return lqr(A, B, np.diag(np.asarray(q, float)), np.array([[float(r)]]))[0]


def closed_loop_poles(vehicle: VehicleConfig, axis: str, q, r: float) -> np.ndarray:
    A, B = attitude_model(vehicle, axis)
    K = attitude_lqr_gain(vehicle, axis, q, r)[None, :]
    return np.linalg.eigvals(A - B @ K)
