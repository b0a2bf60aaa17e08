"""Final check of a planned reference on its dense (200 Hz) samples: margins, violations, feasibility.

Independent of the compiled search kernel on purpose (numpy, on every output
sample): a trajectory is only called feasible if the samples a follower will
actually track clear every obstacle, the other vehicles, the lab bounds, the
roll/pitch and thrust limits, and arrive within the tolerance of T_des.
Margins are positive when satisfied (m, deg, N, s).
"""
from __future__ import annotations

import math

import numpy as np

from .obstacles import signed_distance
from .problem import Problem
from .trajectory import Reference

#: a margin this small below zero is rounding, not a violation (m, deg, N, s)
NUMERIC_SLACK = 1e-9


def _where(ref: Reference, i: int) -> str:
    if i == 0:
        return f"t = {ref.t[i]:.2f} s (the start)"
    if i == len(ref) - 1:
        return f"t = {ref.t[i]:.2f} s (the goal)"
    return f"t = {ref.t[i]:.2f} s"


def other_positions(problem: Problem, t: np.ndarray) -> list[np.ndarray]:
    """Other vehicles' positions (M, 3) at times t, linear in their samples, held at their ends."""
    out = []
    for o in problem.others:
        to = np.arange(o.positions.shape[0]) * o.dt_s
        out.append(np.stack([np.interp(t, to, o.positions[:, ax]) for ax in range(3)], axis=-1))
    return out


def check(problem: Problem, ref: Reference) -> dict:
    """Margins and violations of `ref` against `problem`; dict with 'feasible' and 'violations'."""
    viol: list[dict] = []
    rad = problem.radius_m

    clear, gap = {}, {}
    safe = rad + problem.clearance_margin_m  # required distance from each obstacle's surface
    for name, row in zip(problem.obstacle_names, problem.obstacles):
        surf = signed_distance(row, ref.position) - rad  # gap between the vehicle's sphere and the obstacle
        d = surf - problem.clearance_margin_m
        i = int(np.argmin(d))
        clear[name] = float(d[i])
        gap[name] = float(surf[i])
        if d[i] < -NUMERIC_SLACK:
            viol.append(dict(constraint="clearance", item=name, margin=float(d[i]),
                             detail=f"{name}: {-d[i]:.3f} m inside its safe zone (the obstacle grown by the "
                                    f"vehicle radius {rad:.2f} m + margin {problem.clearance_margin_m:.2f} m) "
                                    f"at {_where(ref, i)}"))

    # the ends themselves: if the start or the goal is not admissible, no trajectory can be
    for label, state in (("start", problem.start), ("goal", problem.goal)):
        p = state[0]
        for name, row in zip(problem.obstacle_names, problem.obstacles):
            d = float(signed_distance(row, p[None, :])[0]) - rad - problem.clearance_margin_m
            if d < -NUMERIC_SLACK:
                viol.append(dict(constraint="clearance", item=name, margin=d, endpoint=label,
                                 detail=f"the {label} ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) is {-d:.3f} m inside the "
                                        f"safe zone of {name}: no trajectory can be feasible"))
        lo = problem.bounds[:, 0] + rad
        hi = problem.bounds[:, 1] - rad
        if np.any(p < lo - NUMERIC_SLACK) or np.any(p > hi + NUMERIC_SLACK):
            detail = (f"the {label} ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) is outside the lab box shrunk by the "
                      f"vehicle radius: no trajectory can be feasible")
            viol.append(dict(constraint="bounds", item=label, margin=float(np.min(np.minimum(p - lo, hi - p))),
                             endpoint=label, detail=detail))

    sep = {}
    for o, pos in zip(problem.others, other_positions(problem, ref.t)):
        dist = np.linalg.norm(ref.position - pos, axis=1)
        i = int(np.argmin(dist))
        sep[o.name] = dict(min_distance_m=float(dist[i]), required_m=o.min_separation_m,
                           margin_m=float(dist[i] - o.min_separation_m))
        if dist[i] - o.min_separation_m < -NUMERIC_SLACK:
            viol.append(dict(constraint="separation", item=o.name, margin=float(dist[i] - o.min_separation_m),
                             detail=f"separation from {o.name}: {dist[i]:.3f} m < required {o.min_separation_m:.3f} m "
                                    f"at {_where(ref, i)}"))

    roll, pitch = ref.attitude[:, 0], ref.attitude[:, 1]
    tilt = np.maximum(np.abs(roll), np.abs(pitch))
    i = int(np.argmax(tilt))
    lim = math.degrees(problem.tilt_limit_rad)
    max_tilt = math.degrees(tilt[i])
    if max_tilt - lim > NUMERIC_SLACK:
        viol.append(dict(constraint="attitude", item="roll/pitch", margin=lim - max_tilt,
                         detail=f"attitude: max |roll|/|pitch| {max_tilt:.2f} deg > limit {lim:.2f} deg "
                                f"at {_where(ref, i)}"))

    thr_hi, thr_lo = float(ref.thrust.max()), float(ref.thrust.min())
    if thr_hi - problem.thrust_max_n > NUMERIC_SLACK:
        viol.append(dict(constraint="thrust", item="max", margin=problem.thrust_max_n - thr_hi,
                         detail=f"thrust: {thr_hi:.2f} N > maximum {problem.thrust_max_n:.2f} N"))
    if problem.thrust_min_n - thr_lo > NUMERIC_SLACK:
        viol.append(dict(constraint="thrust", item="min", margin=thr_lo - problem.thrust_min_n,
                         detail=f"thrust: {thr_lo:.2f} N < minimum {problem.thrust_min_n:.2f} N"))

    bounds = {}
    for ax, name in enumerate("xyz"):
        lo = problem.bounds[ax, 0] + rad
        hi = problem.bounds[ax, 1] - rad
        p = ref.position[:, ax]
        m_lo, m_hi = p - lo, hi - p
        m = np.minimum(m_lo, m_hi)
        i = int(np.argmin(m))
        bounds[name] = float(m[i])
        if m[i] < -NUMERIC_SLACK:
            viol.append(dict(constraint="bounds", item=name, margin=float(m[i]),
                             detail=f"bounds: {name} = {p[i]:.3f} m outside [{lo:.3f}, {hi:.3f}] "
                                    f"(lab box shrunk by the vehicle radius) at {_where(ref, i)}"))

    t_f = float(ref.t[-1])
    t_err = t_f - problem.desired_time_s
    if abs(t_err) - problem.arrival_tolerance_s > NUMERIC_SLACK:
        viol.append(dict(constraint="arrival_time", item="t_f", margin=problem.arrival_tolerance_s - abs(t_err),
                         detail=f"arrival time {t_f:.2f} s vs desired {problem.desired_time_s:.2f} s: error "
                                f"{t_err:+.2f} s beyond +-{problem.arrival_tolerance_s:.2f} s"))

    acc2 = np.sum(ref.acceleration**2, axis=1)
    jerk2 = np.sum(ref.jerk**2, axis=1)
    speed = np.linalg.norm(ref.velocity, axis=1)
    return dict(
        feasible=not viol,
        violations=viol,
        min_clearance_m=min(clear.values()) if clear else None,
        clearance_m=clear,
        min_gap_to_obstacle_m=min(gap.values()) if gap else None,
        safe_distance_from_surface_m=safe,
        separation=sep,
        min_separation_margin_m=min((v["margin_m"] for v in sep.values()), default=None),
        max_tilt_deg=max_tilt,
        tilt_limit_deg=lim,
        tilt_margin_deg=lim - max_tilt,
        max_roll_deg=float(np.degrees(np.abs(roll).max())),
        max_pitch_deg=float(np.degrees(np.abs(pitch).max())),
        thrust_min_n=thr_lo,
        thrust_max_n=thr_hi,
        thrust_limits_n=[problem.thrust_min_n, problem.thrust_max_n],
        thrust_margin_n=min(problem.thrust_max_n - thr_hi, thr_lo - problem.thrust_min_n),
        bounds_margin_m=bounds,
        min_bounds_margin_m=min(bounds.values()),
        arrival_time_s=t_f,
        desired_time_s=problem.desired_time_s,
        arrival_error_s=t_err,
        arrival_tolerance_s=problem.arrival_tolerance_s,
        max_speed_m_s=float(speed.max()),
        path_length_m=float(np.sum(np.linalg.norm(np.diff(ref.position, axis=0), axis=1))),
        effort_acc2_m2_s3=float(np.trapezoid(acc2, ref.t)),
        effort_jerk2_m2_s5=float(np.trapezoid(jerk2, ref.t)),
    )


def reasons(checked: dict) -> str:
    """One line naming every violated constraint (empty when feasible)."""
    return "; ".join(v["detail"] for v in checked["violations"])
