"""Plan a whole IDVD mission (one or more vehicles) and serialise the result as JSON.

`plan_mission(mission, vehicle_cfg)` is what the server calls.  With several
vehicles they are planned in the file's order, each with the vehicles planned
before it as moving obstacles (their 200 Hz references, same clock), which
imposes the separation at every time.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.config import SimConfig, VehicleConfig

from .idvd import Plan, plan
from .problem import IdvdMission, MovingObstacle, build_problem
from .trajectory import Reference

#: the keys an aggregate report always has (the CLI's JSON contract)
SUMMARY_KEYS = ("feasible", "solve_time_s", "min_clearance_m", "max_tilt_deg", "arrival_time_s", "desired_time_s")


@dataclass
class PlanResult:
    """Plans of every vehicle of a mission, in the file's order, and the aggregate report."""

    mission: IdvdMission
    plans: list[Plan]
    report: dict

    @property
    def feasible(self) -> bool:
        return bool(self.report["feasible"])

    @property
    def reference(self) -> Reference:
        """The first vehicle's manoeuvre reference (t = 0 at the end of the hover)."""
        return self.plans[0].reference

    def references(self, with_hover: bool = False) -> dict[str, Reference]:
        """Each vehicle's reference; with_hover prepends the mission's hover (t = 0 at the start of it)."""
        out = {}
        for p in self.plans:
            ref = p.reference
            if with_hover:
                ref = ref.with_hover_prefix(self.mission.hover_before_s, self.mission.sample_rate_hz)
            out[p.problem.name] = ref
        return out

    def to_dict(self, include_reference: bool = False) -> dict:
        d = dict(self.report)
        if include_reference:
            d["references"] = {name: reference_to_dict(r) for name, r in self.references().items()}
        return jsonable(d)

    def to_json(self, include_reference: bool = False, indent: int | None = 2) -> str:
        return json.dumps(self.to_dict(include_reference), indent=indent)


def reference_to_dict(ref: Reference) -> dict:
    return dict(t_s=ref.t, position_m=ref.position, velocity_m_s=ref.velocity, acceleration_m_s2=ref.acceleration,
                jerk_m_s3=ref.jerk, attitude_rad=ref.attitude, thrust_n=ref.thrust)


def jsonable(obj):
    """Plain JSON types: numpy scalars/arrays to floats/lists, non-finite floats to None."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    return obj


def _aggregate(mission: IdvdMission, plans: list[Plan]) -> dict:
    reps = [p.report for p in plans]
    terms: dict[str, float] = {}
    for r in reps:
        for k, v in r["cost_terms"].items():
            terms[k] = terms.get(k, 0.0) + v
    violations = [dict(v, vehicle=r["vehicle"]) for r in reps for v in r["violations"]]
    clear = [r["min_clearance_m"] for r in reps if r["min_clearance_m"] is not None]
    seps = [r["min_separation_margin_m"] for r in reps if r["min_separation_margin_m"] is not None]
    return dict(
        mission=mission.name,
        feasible=all(r["feasible"] for r in reps),
        infeasible_reason="; ".join(f"{r['vehicle']}: {r['infeasible_reason']}" for r in reps if r["infeasible_reason"])
        or None,
        solve_time_s=sum(r["solve_time_s"] for r in reps),
        iterations=sum(r["iterations"] for r in reps),
        evaluations=sum(r["evaluations"] for r in reps),
        min_clearance_m=min(clear) if clear else None,
        max_tilt_deg=max(r["max_tilt_deg"] for r in reps),
        tilt_limit_deg=reps[0]["tilt_limit_deg"],
        arrival_time_s=max(r["arrival_time_s"] for r in reps),
        desired_time_s=max(r["desired_time_s"] for r in reps),
        arrival_error_s=max((r["arrival_error_s"] for r in reps), key=abs),
        cost_total=sum(r["cost_total"] for r in reps),
        cost_terms=terms,
        margins=dict(
            clearance_m=min(clear) if clear else None,
            separation_m=min(seps) if seps else None,
            tilt_deg=min(r["tilt_margin_deg"] for r in reps),
            thrust_n=min(r["thrust_margin_n"] for r in reps),
            bounds_m=min(r["min_bounds_margin_m"] for r in reps),
            arrival_time_s=min(r["arrival_tolerance_s"] - abs(r["arrival_error_s"]) for r in reps),
        ),
        violations=violations,
        hover_before_s=mission.hover_before_s,
        sample_rate_hz=mission.sample_rate_hz,
        vehicles={r["vehicle"]: r for r in reps},
    )


def plan_mission(mission: IdvdMission, vehicle_cfg: VehicleConfig | SimConfig) -> PlanResult:
    """Plan every vehicle of `mission` on the vehicle model `vehicle_cfg`.

    The vehicles are planned in their order in the mission file; each later one treats the earlier
    ones' planned paths as moving obstacles kept `min_separation_m` away.

    Parameters
    ----------
    mission : IdvdMission
        The IDVD mission (`sim.planning.problem.load_mission`): vehicles, obstacles, limits.
    vehicle_cfg : VehicleConfig or SimConfig
        The vehicle model the plans are made for (its mass and limits).

    Returns
    -------
    PlanResult
        One `Plan` per vehicle and the mission's report (the final check on the dense samples).
    """
    vehicle = vehicle_cfg.vehicle if isinstance(vehicle_cfg, SimConfig) else vehicle_cfg
    plans: list[Plan] = []
    for i, vm in enumerate(mission.vehicles):
        others = tuple(MovingObstacle(p.problem.name, 1.0 / mission.sample_rate_hz, p.reference.position,
                                      float(mission.min_separation_m)) for p in plans)
        plans.append(plan(build_problem(mission, vehicle, i, others)))
    return PlanResult(mission=mission, plans=plans, report=_aggregate(mission, plans))


def write_reference_csv(ref: Reference, path: str | Path) -> Path:
    """The reference as CSV: t_s, position, velocity, acceleration, jerk (W), roll/pitch/yaw (rad), thrust (N)."""
    path = Path(path)
    header = ["t_s", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "ax_m_s2", "ay_m_s2", "az_m_s2",
              "jx_m_s3", "jy_m_s3", "jz_m_s3", "roll_rad", "pitch_rad", "yaw_rad", "thrust_n"]
    data = np.column_stack([ref.t, ref.position, ref.velocity, ref.acceleration, ref.jerk, ref.attitude, ref.thrust])
    np.savetxt(path, data, delimiter=",", header=",".join(header), comments="", fmt="%.9g")
    return path
