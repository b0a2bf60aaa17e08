"""IDVD optimiser: Nelder-Mead over the seven varied parameters, restarted from screened guesses.

Procedure (`plan`):
1. Screen a deterministic family of initial guesses (both sides of the path,
   several detour sizes, along-track jerks and speed-factor shapes, plus the
   thesis' appendix C guess) with one batched kernel call on the search nodes.
2. Run Nelder-Mead (scipy.optimize.minimize) from the best guess, then from the
   best guess on the *other* side, and so on, up to `max_starts` runs; stop as
   soon as a run is feasible on the full verify grid (the thesis' N = 200 nodes)
   when `stop_when_feasible`.  Search runs on `nodes_search` nodes with small
   buffers on every limit, so the optimum also holds between nodes.
3. Sample the best run at the output rate (200 Hz) and check every constraint
   on those samples (report.py): only then is the plan called feasible.

The cost (kernel.py) is
  J = w_t ((t_f - T_des)/s_t)^2 + w_e int|a|^2 dt / (L^2/T_des^3)
      + sum_c w_c max(0, buffer_c - margin_c) / s_c
over c = clearance (per obstacle), attitude, thrust (min and max), lab bounds,
speed factor and separation (per other vehicle).  The constraint terms are exact
(L1) penalties, zero for any feasible trajectory.  The effort term is a small
regulariser that makes the optimum unique and the trajectory gentle.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from . import kernel as K
from .polynomials import MAX_COEF, normalized_coefficients
from .problem import Problem
from .report import check, reasons
from .trajectory import Reference, Trajectory

#: bump(s) = h30(s) + h30(1-s) peaks at 1/384 at s = 1/2: a lateral third derivative A (s units)
#: with the opposite one at the goal moves the middle of the path sideways by A/384.
_MID_OFFSET_PER_JERK = float(
    sum(normalized_coefficients(np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(4)) * 0.5 ** np.arange(8))) * 2.0

#: the thesis' initial guess (appendix C), in its own units
THESIS_GUESS = dict(lam0_2pr=0.015, lamf_2pr=0.015, jerk0=0.1, jerk0_angle_deg=135.0, jerkf=0.1,
                    jerkf_angle_deg=-135.0, tauf_over_1000_per_tdes=1.0 / 1000.0)

PARAM_NAMES = ("lambda_d2_start", "lambda_d2_goal", "jerk_or_snap_start", "jerk_or_snap_start_angle",
               "jerk_or_snap_goal", "jerk_or_snap_goal_angle", "kappa", "log_start_lambda_scale")


@dataclass
class Plan:
    """One vehicle's planned trajectory, its 200 Hz reference and its report."""

    problem: Problem
    z: np.ndarray                 # internal parameters (kernel.py)
    trajectory: Trajectory
    reference: Reference          # t from 0 at the start of this plan
    report: dict
    t_offset_s: float = 0.0       # mission time of this plan's t = 0 (re-plans start later)
    history: list = field(default_factory=list)

    @property
    def feasible(self) -> bool:
        return bool(self.report["feasible"])

    def state_at(self, t: float) -> np.ndarray:
        """(4, 3) planned position, velocity, acceleration, jerk at plan time t (s)."""
        return self.trajectory.state_at(t)


# --------------------------------------------------------------------------- parameters
def active_indices(problem: Problem) -> np.ndarray:
    """The seven parameters are always varied (an end's slots 2-5 hold its jerk, or its snap if the jerk is
    given); a re-plan also varies the scale of the start speed factor (slot 7)."""
    return np.arange(K.N_Z if problem.vary_start_lambda else 7)


def simplex_steps(problem: Problem) -> np.ndarray:
    """Initial simplex edge per internal parameter; snap slots use their own step."""
    st = problem.settings
    step = np.append(np.asarray(st.simplex_step, dtype=float), st.simplex_step_lambda0)
    for e in range(2):
        if not problem.jerk_free[e]:
            step[2 + 2 * e: 4 + 2 * e] = st.simplex_step_snap
    return step


def thesis_parameters(problem: Problem, z: np.ndarray) -> dict:
    """The internal parameters in the thesis' units (appendix C): lambda'' per tau^2, x''' per tau^3, tau_f."""
    lc = np.empty(6)
    scale = math.exp(z[7])
    K.lambda_coefficients(z[0], z[1], problem.start_lambda * scale, problem.start_dlambda_ds * scale, lc)
    tau_f = z[6] * problem.desired_time_s / K.time_scale(lc)
    out = dict(lambda_d2_start=z[0] / tau_f**2, lambda_d2_goal=z[1] / tau_f**2, tau_f=tau_f,
               tau_f_over_1000=tau_f / 1000.0, lambda_start=problem.start_lambda * scale,
               kappa_arrival_over_desired=float(z[6]))
    for e, name in ((0, "start"), (1, "goal")):
        mag, ang = z[2 + 2 * e], math.degrees(z[3 + 2 * e])
        if mag < 0:  # the search may pass through zero: report a positive magnitude
            mag, ang = -mag, ang + 180.0
        ang = (ang + 180.0) % 360.0 - 180.0
        free = bool(problem.jerk_free[e])
        # tau-derivatives: x''' = d3x/ds3 / tau_f^3 (jerk varied), x'''' = d4x/ds4 / tau_f^4 (snap varied)
        out[f"jerk_{name}_tau"] = mag * problem.length_scale_m / tau_f**3 if free else None
        out[f"jerk_{name}_angle_deg"] = ang if free else None
        out[f"snap_{name}_tau"] = None if free else mag * problem.length_scale_m / tau_f**4
        out[f"snap_{name}_angle_deg"] = None if free else ang
    return out


def _thesis_z(problem: Problem) -> np.ndarray:
    """Appendix C's initial guess mapped to the internal parameters."""
    g = THESIS_GUESS
    tau_f = problem.desired_time_s * 1000.0 * g["tauf_over_1000_per_tdes"]
    z0, z1 = g["lam0_2pr"] * tau_f**2, g["lamf_2pr"] * tau_f**2
    lc = np.empty(6)
    K.lambda_coefficients(z0, z1, 1.0, 0.0, lc)
    kappa = tau_f * K.time_scale(lc) / problem.desired_time_s
    L = problem.length_scale_m
    return np.array([z0, z1, g["jerk0"] * tau_f**3 / L, math.radians(g["jerk0_angle_deg"]),
                     g["jerkf"] * tau_f**3 / L, math.radians(g["jerkf_angle_deg"]), kappa, 0.0])


def _track_axes(problem: Problem) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal along-track unit u (start -> goal, North if they coincide) and its left normal n."""
    d = problem.goal[0, :2] - problem.start[0, :2]
    nd = np.linalg.norm(d)
    u = d / nd if nd > 1e-9 else np.array([1.0, 0.0])
    return u, np.array([-u[1], u[0]])


def initial_guesses(problem: Problem) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic candidate z (B, 8) and their side (+1 left, -1 right, 0 straight).

    Ends with a free jerk (the thesis' case): start jerk = L (f u + a n) and goal
    jerk = L (f u - b n) in s units, where a, b are chosen so that the middle of the
    path moves `offset` m sideways, the detour symmetric or skewed towards the start
    or the goal.  An end whose jerk is given varies its snap instead: zero, or one of
    `snap_per_m` (times L) to either side of the track.
    """
    ig = problem.settings.initial_guess
    u, n = _track_axes(problem)
    L = problem.length_scale_m
    rows, sides = [], []

    def polar(v: np.ndarray) -> tuple[float, float]:
        return float(np.hypot(*v) / L), float(math.atan2(v[1], v[0]))

    skews = (1.0, 0.5, 2.0) if all(problem.jerk_free) else (1.0,)  # ratio of the goal's lateral jerk to the start's
    snaps = [(0.0, 0.0)] + [(side, m) for m in ig.snap_per_m if m > 0 for side in (1.0, -1.0)]
    for lam2 in ig.lambda_d2:
        for fwd in ig.forward_jerk:
            for off in ig.lateral_offset_m:
                for side in ((1.0, -1.0) if off > 0 else (0.0,)):
                    for skew in (skews if off > 0 else (1.0,)):
                        a_mid = side * off / _MID_OFFSET_PER_JERK  # total lateral jerk for that offset
                        a0 = 2.0 * a_mid / (1.0 + skew)
                        jerks = (fwd * L * u + a0 * n, fwd * L * u - skew * a0 * n)
                        for s0 in (snaps if not problem.jerk_free[0] else [None]):
                            for s1 in (snaps if not problem.jerk_free[1] else [None]):
                                row = [lam2, lam2]
                                for e, sn in ((0, s0), (1, s1)):
                                    if sn is None:
                                        row += polar(jerks[e])
                                    else:
                                        row += polar(sn[0] * sn[1] * L * n) if sn[1] > 0 else (0.0, 0.0)
                                row += [1.0, 0.0]  # kappa = 1: on time; lambda(0) as given
                                rows.append(row)
                                sides.append(side if any(problem.jerk_free) else (s0 or (0.0,))[0])
    if ig.thesis_guess and all(problem.jerk_free):
        rows.append(_thesis_z(problem))
        sides.append(1.0)
    # identical rows (e.g. offsets that only differ in an end that is not varied) are screened once
    _, idx = np.unique(np.array(rows, dtype=float), axis=0, return_index=True)
    keep = np.sort(idx)
    return np.array(rows, dtype=float)[keep], np.array(sides)[keep]


# --------------------------------------------------------------------------- search
class _Objective:
    """Cost of the active parameters, in units of the initial simplex steps (x = (z_active - z_start) / step)."""

    def __init__(self, problem: Problem, n_nodes: int, search: bool, z_base: np.ndarray, step: np.ndarray):
        self.inp = problem.kernel_inputs(search)
        self.s = np.linspace(0.0, 1.0, n_nodes)
        self.active = active_indices(problem)
        self.z = z_base.copy()
        self.z0 = z_base[self.active].copy()
        self.step = step[self.active]
        self.terms = np.empty(K.N_TERMS)
        self.margins = np.empty(K.N_MARGINS)
        self.nfev = 0
        i = self.inp
        self._args = (i["bc"], i["jerk_free"], i["scal"], i["obstacles"], i["bounds"], i["others"], i["others_meta"],
                      self.s, self.terms, self.margins)

    def z_of(self, x: np.ndarray) -> np.ndarray:
        z = self.z.copy()
        z[self.active] = self.z0 + x * self.step
        return z

    def __call__(self, x: np.ndarray) -> float:
        self.nfev += 1
        self.z[self.active] = self.z0 + x * self.step
        return K.evaluate(self.z, *self._args)


def evaluate_z(problem: Problem, z: np.ndarray, n_nodes: int, search: bool = False) -> tuple[float, dict, dict]:
    """Total cost, terms and margins of z on n_nodes (no search buffers unless `search`)."""
    inp = problem.kernel_inputs(search)
    terms = np.empty(K.N_TERMS)
    margins = np.empty(K.N_MARGINS)
    total = K.evaluate(np.asarray(z, dtype=float), inp["bc"], inp["jerk_free"], inp["scal"], inp["obstacles"],
                       inp["bounds"], inp["others"], inp["others_meta"], np.linspace(0.0, 1.0, n_nodes), terms,
                       margins)
    margins[K.M_TIME] += problem.arrival_tolerance_s
    return float(total), dict(zip(K.TERM_NAMES, map(float, terms))), dict(zip(K.MARGIN_NAMES, map(float, margins)))


def _grid_feasible(margins: dict, has_obstacles: bool, has_others: bool) -> bool:
    keys = ["tilt_rad", "thrust_max_n", "thrust_min_n", "bounds_m", "speed_factor", "arrival_time_s"]
    if has_obstacles:
        keys.append("clearance_m")
    if has_others:
        keys.append("separation_m")
    return all(margins[k] >= 0.0 for k in keys)


def trajectory_of(problem: Problem, z: np.ndarray) -> Trajectory:
    inp = problem.kernel_inputs(False)
    coef = np.empty((3, MAX_COEF))
    lc = np.empty(6)
    tau_f = K.build(np.asarray(z, dtype=float), inp["bc"], inp["jerk_free"], inp["scal"], coef, lc)
    degree = 7 + int(not problem.jerk_free[0]) + int(not problem.jerk_free[1])  # eq. 60, d = 3 or 4 per end
    coef = coef[:, : degree + 1].copy()
    return Trajectory(coef=coef, lam_coef=lc, tau_f=float(tau_f), heading_rad=problem.heading_rad,
                      gravity_m_s2=problem.gravity_m_s2, mass_kg=problem.mass_kg)


def _nelder_mead(problem: Problem, z_start: np.ndarray) -> tuple[np.ndarray, float, int, int]:
    st = problem.settings
    obj = _Objective(problem, st.nodes_search, True, z_start, simplex_steps(problem))
    n = obj.active.size
    simplex = np.vstack([np.zeros(n), np.eye(n)])
    res = minimize(obj, np.zeros(n), method="Nelder-Mead",
                   options=dict(initial_simplex=simplex, xatol=st.xatol, fatol=st.fatol, maxfev=st.max_evaluations,
                                adaptive=False))
    return obj.z_of(res.x), float(res.fun), int(res.nit), int(obj.nfev)


def solve(problem: Problem, seeds: list[np.ndarray] | None = None) -> tuple[np.ndarray, dict]:
    """Best internal parameters z and the search statistics (no sampling).

    seeds: extra initial guesses (internal z), e.g. the previous plan when re-planning;
    the best-screened seed is run first, then the generic guesses as usual.
    """
    st = problem.settings
    t0 = time.perf_counter()
    cands, sides = initial_guesses(problem)
    seed_side = 2.0  # a group of its own
    if seeds:
        cands = np.vstack([cands, np.asarray(seeds, dtype=float).reshape(-1, K.N_Z)])
        sides = np.concatenate([sides, np.full(len(seeds), seed_side)])
    inp = problem.kernel_inputs(True)
    costs = np.empty(cands.shape[0])
    K.evaluate_batch(cands, inp["bc"], inp["jerk_free"], inp["scal"], inp["obstacles"], inp["bounds"], inp["others"],
                     inp["others_meta"], np.linspace(0.0, 1.0, st.nodes_search), costs)
    order = np.argsort(costs, kind="stable")
    # alternate sides: best overall, best of the other side, next best of the first side, ...
    # (the straight guesses form a third group, the seeds a fourth that goes first)
    by_side = {s: [int(i) for i in order if sides[i] == s] for s in (1.0, -1.0, 0.0)}
    starts: list[int] = [int(i) for i in order if sides[i] == seed_side][:1]
    generic = [i for i in order if sides[i] != seed_side]
    first_side = sides[generic[0]]
    seq = list(dict.fromkeys([first_side, -first_side, 0.0, 1.0, -1.0]))  # every group, best side first
    while len(starts) < min(st.max_starts, len(order)):
        progressed = False
        for s in seq:
            if by_side.get(s):
                starts.append(by_side[s].pop(0))
                progressed = True
                if len(starts) >= st.max_starts:
                    break
        if not progressed:
            break
    has_obs = problem.obstacles.shape[0] > 0
    has_oth = bool(problem.others)
    runs = []
    best = None
    for i in starts:
        z, f, nit, nfev = _nelder_mead(problem, cands[i])
        total, _, margins = evaluate_z(problem, z, st.nodes_verify)
        ok = _grid_feasible(margins, has_obs, has_oth)
        runs.append(dict(start_index=int(i), side=float(sides[i]), screened_cost=float(costs[i]), cost=f,
                         iterations=nit, evaluations=nfev, feasible_on_grid=ok))
        key = (not ok, total)
        if best is None or key < best[0]:
            best = (key, z)
        if ok and st.stop_when_feasible:
            break
    stats = dict(candidates=int(cands.shape[0]), runs=runs, iterations=sum(r["iterations"] for r in runs),
                 evaluations=sum(r["evaluations"] for r in runs) + int(cands.shape[0]),
                 search_time_s=time.perf_counter() - t0)
    return best[1], stats


def plan(problem: Problem, t_offset_s: float = 0.0, seeds: list[np.ndarray] | None = None) -> Plan:
    """Plan one vehicle: optimise, sample at the output rate, check on the samples, report."""
    jit_s = K.warm_up()
    t0 = time.perf_counter()
    z, stats = solve(problem, seeds)
    traj = trajectory_of(problem, z)
    ref = traj.sample(problem.sample_rate_hz)
    checked = check(problem, ref)
    total, terms, grid_margins = evaluate_z(problem, z, problem.settings.nodes_verify)
    solve_time = time.perf_counter() - t0
    report = dict(
        vehicle=problem.name,
        feasible=checked["feasible"],
        infeasible_reason=reasons(checked) or None,
        solve_time_s=solve_time,
        search_time_s=stats["search_time_s"],
        jit_warmup_s=jit_s,
        iterations=stats["iterations"],
        evaluations=stats["evaluations"],
        restarts=len(stats["runs"]),
        runs=stats["runs"],
        cost_total=total,
        cost_terms=terms,
        parameters=thesis_parameters(problem, z),
        parameters_internal=dict(zip(PARAM_NAMES, map(float, z))),
        **{k: v for k, v in checked.items() if k not in ("feasible",)},
    )
    return Plan(problem=problem, z=z, trajectory=traj, reference=ref, report=report, t_offset_s=t_offset_s)
