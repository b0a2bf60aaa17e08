"""Re-planning in flight (thesis Fig. 62 'update switch'): plan again from the current state to the same goal.

The new plan starts from the current state with its position, velocity,
acceleration *and jerk* imposed as the start boundary conditions (the start
jerk is then no longer varied), so the reference is continuous up to the third
derivative at the splice; it keeps the goal, the obstacles and the limits, and
aims at the same absolute arrival time (T_des - t_now remaining).
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from .idvd import Plan, plan as _plan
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


def replan(plan: Plan, t_now: float, current_state) -> Plan:
    """A new plan from `current_state` at plan time `t_now` (s since `plan` started) to the same goal.

    The returned plan's reference starts at t = 0 = the splice; its `t_offset_s`
    is the mission time of the splice.  Its start state equals `current_state`
    exactly, up to the jerk.
    """
    state = as_state(current_state)
    pb = plan.problem
    # aim at the same absolute arrival time; if that is already (nearly) past, ask for the tolerance
    remaining = max(pb.desired_time_s - float(t_now), pb.arrival_tolerance_s)
    new_pb = pb.with_start(state, remaining).with_others(_rebased_others(pb.others, float(t_now)))
    new = _plan(new_pb, t_offset_s=plan.t_offset_s + float(t_now))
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
