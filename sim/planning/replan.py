"""Re-planning in flight (thesis Fig. 62 'update switch'): plan again from the current state to the same goal.

The new plan starts from the current state with its position, velocity,
acceleration *and jerk* imposed as the start boundary conditions, so the
reference is continuous up to the third derivative at the splice; the start's
two varied numbers become its snap (d0 = 4, eq. 60).  It keeps the goal, the
obstacles and the limits, and aims at the same absolute arrival time (T_des -
t_now remaining).  Its speed factor starts at the old plan's value and slope at
the splice, and the old plan's remainder, rewritten in the new parameters, is
the first initial guess: with an undisturbed state the search starts from (and
stays near) the old plan; with a disturbed one it corrects from there.
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from . import kernel as K
from .idvd import Plan, plan as _plan
from .polynomials import eval_normalized
from .speed import eval_lambda
from .problem import MovingObstacle
from .trajectory import Reference


def as_state(state) -> np.ndarray:
    """A state as a (4, 3) array [position, velocity, acceleration, jerk] (W frame; m, m/s, m/s^2, m/s^3).

    Accepts a (4, 3) / (12,) array, a sequence of four 3-vectors, or a mapping with
    keys position, velocity, acceleration, jerk (missing derivatives are zero).
    A bare position (3,) is a state at rest.
    """
    if isinstance(state, Mapping):
        keys = ("position", "velocity", "acceleration", "jerk")
        rows = [np.asarray(state.get(k, np.zeros(3)), dtype=float).reshape(3) for k in keys]
        return np.stack(rows)
    arr = np.asarray(state, dtype=float)
    if arr.shape == (3,):
        return np.vstack([arr, np.zeros((3, 3))])
    if arr.size == 12:
        return arr.reshape(4, 3)
    raise ValueError(f"a state needs position, velocity, acceleration, jerk (4 x 3 values), got shape {arr.shape}")


def _rebased_others(others: Sequence[MovingObstacle], t_now: float) -> tuple[MovingObstacle, ...]:
    """Other vehicles' samples from t_now on (their clock shifted so that the new plan's t = 0 is t_now)."""
    out = []
    for o in others:
        to = np.arange(o.positions.shape[0]) * o.dt_s
        tn = t_now + np.arange(max(2, int(np.ceil((to[-1] - t_now) / o.dt_s)) + 1)) * o.dt_s
        pos = np.stack([np.interp(tn, to, o.positions[:, ax]) for ax in range(3)], axis=-1)
        out.append(MovingObstacle(o.name, o.dt_s, pos, o.min_separation_m))
    return tuple(out)


def continuation(old: Plan, t_now: float, start_position: np.ndarray,
                 new_desired_time_s: float) -> tuple[float, float, np.ndarray]:
    """The old plan from t_now on, written in the new plan's parameters: (lambda(0), dlambda/ds(0), z).

    The rest of a polynomial path is a polynomial of the same degree in the new arc
    s' = (s - s_now) / (1 - s_now), and lambda_new(s') = lambda_old(s) keeps lambda = 1,
    lambda' = 0 at the goal; only lambda(0) and its slope differ from 1 and 0, so the
    new problem takes them as given.  The new start (jerk imposed) varies its snap:
    the seed sets it to the old path's (horizontal part) and the goal jerk to the old
    one, so that from the planned state the seed reproduces the old plan.
    start_position: where the new plan starts (sets the jerk/snap normalisation).
    """
    tr = old.trajectory
    s_now = float(tr.s_of_t(np.array([t_now]))[0])
    w = 1.0 - s_now
    lam = eval_lambda(tr.lam_coef, np.array([s_now, 1.0]), 2)  # (3 orders, 2 points)
    lam0, dlam0 = float(lam[0, 0]), float(lam[1, 0] * w)
    z = np.zeros(K.N_Z)
    z[0] = lam[2, 0] * w**2
    z[1] = lam[2, 1] * w**2
    deriv = eval_normalized(tr.coef, np.array([s_now, 1.0]), 4)  # (5 orders, 3 axes, 2 points)
    # the new problem's length scale (problem.Problem.length_scale_m)
    L = max(float(np.linalg.norm(old.problem.goal[0] - np.asarray(start_position, dtype=float))), 1.0)
    snap = deriv[4, :2, 0] * w**4
    jerk_goal = deriv[3, :2, 1] * w**3
    z[2], z[3] = float(np.hypot(*snap)) / L, float(np.arctan2(snap[1], snap[0]))
    z[4], z[5] = float(np.hypot(*jerk_goal)) / L, float(np.arctan2(jerk_goal[1], jerk_goal[0]))
    lc = np.empty(6)
    K.lambda_coefficients(z[0], z[1], lam0, dlam0, lc)
    z[6] = tr.tau_f * w * K.time_scale(lc) / new_desired_time_s  # same tau length: tau_f_new = tau_f_old w
    return lam0, dlam0, z


def replan(plan: Plan, t_now: float, current_state) -> Plan:
    """A new plan from `current_state` at plan time `t_now` (s since `plan` started) to the same goal.

    The returned plan's reference starts at t = 0 = the splice; its `t_offset_s`
    is the mission time of the splice.  Its start state equals `current_state`
    exactly, up to the jerk.
    """
    state = as_state(current_state)
    pb = plan.problem
    t_now = float(t_now)
    # aim at the same absolute arrival time; if that is already (nearly) past, ask for the tolerance
    remaining = max(pb.desired_time_s - t_now, pb.arrival_tolerance_s)
    lam0, dlam0, seed = continuation(plan, min(t_now, float(plan.reference.t[-1])), state[0], remaining)
    new_pb = pb.with_start(state, remaining, lam0, dlam0).with_others(_rebased_others(pb.others, t_now))
    new = _plan(new_pb, t_offset_s=plan.t_offset_s + t_now, seeds=[seed])
    new.history = plan.history + [dict(t_now=float(t_now), t_offset_s=plan.t_offset_s)]
    return new


def splice(old: Plan, new: Plan) -> Reference:
    """The flown reference in the old plan's time: old samples before the splice, then the new plan's."""
    t_splice = new.t_offset_s - old.t_offset_s
    keep = old.reference.t < t_splice - 1e-12
    r, n = old.reference, new.reference.shifted(t_splice)
    cat = lambda a, b: np.concatenate([a[keep], b])  # noqa: E731 - local helper
    return Reference(cat(r.t, n.t), cat(r.position, n.position), cat(r.velocity, n.velocity),
                     cat(r.acceleration, n.acceleration), cat(r.jerk, n.jerk), cat(r.attitude, n.attitude),
                     cat(r.thrust, n.thrust))


def needs_replan(reference_state, measured_state, threshold_m: float) -> bool:
    """Discrepancy test of the update switch: True when the position error exceeds threshold_m (m).

    Both states as accepted by `as_state` (only the positions are compared).
    """
    ref = as_state(reference_state)[0]
    meas = as_state(measured_state)[0]
    return bool(np.linalg.norm(meas - ref) > threshold_m)
