"""The planned trajectory in closed form, and its sampling in time (the 200 Hz reference).

A `Trajectory` holds the three path polynomials r(s) and the speed factor
lambda(s) on the normalised arc s = tau / tau_f in [0, 1].  Sampling at given
times inverts t(s) = tau_f int ds / lambda (a dense node grid, then a cubic
Hermite inverse using ds/dt = lambda / tau_f, error ~1e-12 s), evaluates the
polynomials exactly at those s and converts the derivatives to time by the
chain rule (eq. 72) and to attitude/thrust by flatness (eq. 50).  So velocity,
acceleration and jerk are the exact derivatives of the sampled position, not
finite differences (the thesis resamples with pchip instead).

Frames/units: W (x North, y West, z Up); m, s, rad, N.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from .flatness import attitude_thrust
from .polynomials import eval_normalized
from .speed import chain_rule, eval_lambda, node_times

#: inversion-grid nodes per output sample (cubic Hermite inverse: error ~1e-12 s even at 1 node per 4 samples)
_NODES_PER_SAMPLE = 0.25
_MIN_NODES = 200


@dataclass(frozen=True)
class Reference:
    """A reference sampled in time: what a follower tracks (arrays share the first axis)."""

    t: np.ndarray             # (K,) s, from the start of the manoeuvre
    position: np.ndarray      # (K, 3) m
    velocity: np.ndarray      # (K, 3) m/s
    acceleration: np.ndarray  # (K, 3) m/s^2
    jerk: np.ndarray          # (K, 3) m/s^3
    attitude: np.ndarray      # (K, 3) roll, pitch, yaw, rad
    thrust: np.ndarray        # (K,) total thrust, N

    def __len__(self) -> int:
        return self.t.shape[0]

    def state(self, i: int) -> np.ndarray:
        """(4, 3) position, velocity, acceleration, jerk of sample i."""
        return np.stack([self.position[i], self.velocity[i], self.acceleration[i], self.jerk[i]])

    def shifted(self, dt: float) -> "Reference":
        return Reference(self.t + dt, self.position, self.velocity, self.acceleration, self.jerk, self.attitude,
                         self.thrust)

    def with_hover_prefix(self, hover_s: float, rate_hz: float) -> "Reference":
        """Prepend hover_s seconds holding the first sample (the thesis flies 20 s of hover first).

        Meant for a start at rest: velocity, acceleration and jerk are zero during the
        hover, position, attitude and thrust those of the first sample; t shifts by hover_s.
        """
        n = int(round(hover_s * rate_hz))
        if n <= 0:
            return self
        th = np.arange(n) / rate_hz
        zero3 = np.zeros((n, 3))

        def hold(a: np.ndarray) -> np.ndarray:
            return np.repeat(a[:1], n, axis=0)

        return Reference(
            np.concatenate([th, self.t + hover_s]),
            np.concatenate([hold(self.position), self.position]),
            np.concatenate([zero3, self.velocity]),
            np.concatenate([zero3, self.acceleration]),
            np.concatenate([zero3, self.jerk]),
            np.concatenate([hold(self.attitude), self.attitude]),
            np.concatenate([hold(self.thrust), self.thrust]),
        )


@dataclass(frozen=True)
class Trajectory:
    """r(s) coefficients (3, degree + 1), lambda(s) coefficients (6,), tau_f, and the constants of the flatness map."""

    coef: np.ndarray
    lam_coef: np.ndarray
    tau_f: float
    heading_rad: float
    gravity_m_s2: float
    mass_kg: float

    def node_grid(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        s = np.linspace(0.0, 1.0, n)
        return s, node_times(self.lam_coef, s, self.tau_f)

    @property
    def duration_s(self) -> float:
        return float(self.node_grid(4 * _MIN_NODES)[1][-1])

    def s_of_t(self, t: np.ndarray, n_nodes: int | None = None) -> np.ndarray:
        """Normalised arc s at times t (s), clipped to [0, 1] outside the manoeuvre."""
        t = np.asarray(t, dtype=float)
        n = max(_MIN_NODES, n_nodes or 0)
        s, tn = self.node_grid(n)
        lam = eval_lambda(self.lam_coef, s, 0)[0]
        inv = CubicHermiteSpline(tn, s, lam / self.tau_f)
        return np.clip(inv(np.clip(t, 0.0, tn[-1])), 0.0, 1.0)

    def evaluate_s(self, s: np.ndarray) -> dict[str, np.ndarray]:
        """Position and time derivatives (W), attitude and thrust at arc values s (M,)."""
        s = np.asarray(s, dtype=float)
        d = eval_normalized(self.coef, s, 3)  # (4, 3, M)
        lam, dlam, ddlam = eval_lambda(self.lam_coef, s, 2)
        mu = lam / self.tau_f  # ds/dt
        vel, acc, jerk = chain_rule(mu, dlam / self.tau_f, ddlam / self.tau_f, d[1], d[2], d[3])
        acc_t = acc.T
        phi, theta, thrust = attitude_thrust(acc_t, self.heading_rad, self.gravity_m_s2, self.mass_kg)
        att = np.stack([phi, theta, np.full_like(phi, self.heading_rad)], axis=-1)
        return dict(position=d[0].T, velocity=vel.T, acceleration=acc_t, jerk=jerk.T, attitude=att, thrust=thrust,
                    speed_factor=lam)

    def sample(self, rate_hz: float) -> Reference:
        """Uniform samples t = k / rate_hz up to the arrival time, plus the arrival itself if it falls between."""
        t_end = self.duration_s
        k = int(np.floor(t_end * rate_hz + 1e-9))
        t = np.arange(k + 1) / rate_hz
        if t_end - t[-1] > 1e-9:
            t = np.append(t, t_end)
        n_nodes = int(np.ceil(t_end * rate_hz * _NODES_PER_SAMPLE)) + 1
        return self.sample_at(t, n_nodes)

    def sample_at(self, t: np.ndarray, n_nodes: int | None = None) -> Reference:
        t = np.asarray(t, dtype=float)
        ev = self.evaluate_s(self.s_of_t(t, n_nodes))
        return Reference(t, ev["position"], ev["velocity"], ev["acceleration"], ev["jerk"], ev["attitude"],
                         ev["thrust"])

    def state_at(self, t: float) -> np.ndarray:
        """(4, 3) position, velocity, acceleration, jerk at time t (s) from the manoeuvre's start."""
        ev = self.evaluate_s(self.s_of_t(np.array([t])))
        return np.stack([ev["position"][0], ev["velocity"][0], ev["acceleration"][0], ev["jerk"][0]])
