"""The airframe as data: rotors (where, which way they spin, what a command gives), and what follows from them.

A vehicle file (`configs/vehicle/*.yaml`, `VehicleConfig`) lists its rotors:
position in the body frame B (x forward, y left, z up, m, from the centre of
gravity), spin seen from above, and thrust and reaction torque as polynomials
in the motor state v (the command above idle after the motor lag, in the
vehicle's native command unit).  Everything that depends on the geometry is
derived here, once, from that list:

* the wrench of one rotor: thrust F along body +z gives the moments
  (y F, -x F, 0); its reaction torque tau acts against its spin, so about
  body z it is -s tau with s = +1 for a counter-clockwise rotor;
* the allocation matrix `allocation` (4 x N): collective thrust and roll,
  pitch, yaw moments per unit command increment of each rotor, linearized at
  hover;
* the mixer `mixer` (N x 4): rotor command increments per unit of the four
  control channels (thrust, roll, pitch, yaw), from the pseudo-inverse of the
  allocation, each column scaled to a largest entry of 1 (for the Qball-X4
  exactly the thesis' +-1 mixer of model.md eq. 34);
* `channel_gain` (4 x 4) = allocation @ mixer: the wrench per unit channel
  (diagonal for a symmetric frame) and its inverse, which the LQR design, the
  SO(3) follower's inverse rotor model and the diagnosis use.

The dynamics (`sim/dynamics.py`), the flight software's mixer, the LQR design,
the SO(3) follower, the diagnosis model and the emulator all take these arrays
from here; none of them knows how many rotors there are or where.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

MAX_ROTORS = 8        # slots reserved per rotor quantity in the flat arrays of the compiled core
POLY_TERMS = 4        # thrust and torque polynomials up to cubic
CHANNELS = ("thrust", "roll", "pitch", "yaw")
SPIN_SIGN = {"ccw": 1.0, "cw": -1.0}


def poly_eval(c, v):
    """sum c_k v^k (ascending coefficients), Horner's rule; v scalar or array."""
    out = 0.0 * np.asarray(v, float)
    for ck in reversed(list(c)):
        out = out * v + ck
    return out


def poly_slope(c, v):
    """d/dv of sum c_k v^k."""
    return poly_eval([k * ck for k, ck in enumerate(c)][1:] or [0.0], v)


def poly_solve(c, target: float, v_max: float) -> float:
    """The v in [0, v_max] where the increasing polynomial reaches target (bisection; NaN when out of range)."""
    c = [float(ck) for ck in c]
    if all(ck == 0.0 for ck in c[2:]) and len(c) > 1 and c[1] > 0.0:
        v = (target - c[0]) / c[1]          # linear: exact
        return v if 0.0 <= v <= v_max else float("nan")
    lo, hi = 0.0, float(v_max)
    if not float(poly_eval(c, lo)) <= target <= float(poly_eval(c, hi)):
        return float("nan")
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if float(poly_eval(c, mid)) < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@dataclass(frozen=True)
class Airframe:
    """Derived geometry and actuator maps of one vehicle (see module doc); arrays indexed by rotor."""

    position_m: np.ndarray      # (N, 3) rotor hub in B, m
    spin: np.ndarray            # (N,) +1 counter-clockwise seen from above, -1 clockwise
    thrust_poly: np.ndarray     # (N, POLY_TERMS) F = sum c_k v^k, N
    torque_poly: np.ndarray     # (N, POLY_TERMS) tau = sum c_k v^k, N m (magnitude)
    bandwidth_rad_s: np.ndarray  # (N,) motor lag 1 / time constant
    mass_kg: float
    gravity_m_s2: float
    command_span: float         # pwm_max - idle: the largest motor state, native command unit

    @property
    def n(self) -> int:
        return len(self.spin)

    @cached_property
    def hub_rows(self) -> np.ndarray:
        """(3, N): hub x, hub y (m) and spin of each rotor, one contiguous array (the diagnosis model's kernel)."""
        return np.ascontiguousarray([self.position_m[:, 0], self.position_m[:, 1], self.spin], dtype=float)

    def thrust(self, v) -> np.ndarray:
        """Rotor thrusts (.., N), N, for motor states v (.., N)."""
        v = np.maximum(np.asarray(v, float), 0.0)
        return np.stack([poly_eval(self.thrust_poly[i], v[..., i]) for i in range(self.n)], axis=-1)

    def torque(self, v) -> np.ndarray:
        v = np.maximum(np.asarray(v, float), 0.0)
        return np.stack([poly_eval(self.torque_poly[i], v[..., i]) for i in range(self.n)], axis=-1)

    def wrench(self, F: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """(.., 4) collective thrust (N) and body moments Mx, My, Mz (N m) of rotor thrusts F and torques tau (.., N)."""
        x, y = self.position_m[:, 0], self.position_m[:, 1]
        return np.stack([F.sum(-1), (F * y).sum(-1), -(F * x).sum(-1), -(tau * self.spin).sum(-1)], axis=-1)

    @cached_property
    def hover_state(self) -> np.ndarray:
        """(N,) motor state at which each rotor carries an equal share of the weight, command above idle."""
        share = self.mass_kg * self.gravity_m_s2 / self.n
        return np.array([poly_solve(self.thrust_poly[i], share, self.command_span) for i in range(self.n)])

    @cached_property
    def thrust_slope(self) -> np.ndarray:
        """(N,) dF/dv at hover, N per command unit (the linear thrust gain K of the Qball)."""
        return np.array([float(poly_slope(self.thrust_poly[i], self.hover_state[i])) for i in range(self.n)])

    @cached_property
    def torque_slope(self) -> np.ndarray:
        return np.array([float(poly_slope(self.torque_poly[i], self.hover_state[i])) for i in range(self.n)])

    @cached_property
    def allocation(self) -> np.ndarray:
        """(4, N) d(thrust, Mx, My, Mz) / d(v_i) at hover."""
        x, y = self.position_m[:, 0], self.position_m[:, 1]
        k, ky = self.thrust_slope, self.torque_slope
        return np.vstack([k, y * k, -x * k, -self.spin * ky])

    @cached_property
    def mixer(self) -> np.ndarray:
        """(N, 4) rotor command increments per unit channel (thrust, roll, pitch, yaw); columns peak at 1."""
        P = np.linalg.pinv(self.allocation)
        peak = np.abs(P).max(axis=0)
        if np.any(peak <= 0) or np.linalg.matrix_rank(self.allocation) < 4:
            raise ValueError("the rotors cannot produce thrust and all three moments independently "
                             "(allocation matrix of rank < 4): check positions and spins")
        # rounded at 1e-12: exact 0, +-1, +-0.5 where the geometry gives them (pinv leaves ulps)
        return np.round(P / peak, 12) + 0.0

    @cached_property
    def channel_gain(self) -> np.ndarray:
        """(4, 4) wrench (N, N m) per unit channel: allocation @ mixer."""
        return self.allocation @ self.mixer

    @cached_property
    def channel_gain_inv(self) -> np.ndarray:
        return np.linalg.inv(self.channel_gain)

    @property
    def hover_channel(self) -> float:
        """The thrust channel at hover (mean hover state over the thrust column), command above idle."""
        return float(np.mean(self.hover_state / self.mixer[:, 0]))

    @property
    def max_thrust_n(self) -> float:
        """All rotors at full command, N."""
        return float(self.thrust(np.full(self.n, self.command_span)).sum())

    @property
    def mean_bandwidth_rad_s(self) -> float:
        return float(np.mean(self.bandwidth_rad_s))
