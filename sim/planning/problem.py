"""IDVD mission files (pydantic, validated) and the numeric planning problem built from them.

A mission file (`configs/missions/*.yaml`, ``kind: idvd``) gives one or more
vehicles' start and goal states, the obstacles, the lab bounds, the limits and
the planner settings; `Problem` is what the optimiser of one vehicle needs, in
arrays.  World frame W: x North, y West, z Up; metres, seconds, degrees in the
files (radians inside).

Limits come from the vehicle config unless the mission overrides them:
roll/pitch limit `max_tilt_deg`, total thrust up to 4 K (pwm_max - pwm_min)
(times `limits.thrust_max_fraction`), vehicle radius `radius_m`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Literal, Union, get_args

import numpy as np
import yaml
from pydantic import AfterValidator, Field, model_validator

from sim.config import CONFIG_DIR, ConfigError, VehicleConfig, _Strict, validate

from . import kernel as K
from .obstacles import ROW_LEN, box_row, cylinder_row, describe, sphere_row

MISSION_DIR = CONFIG_DIR / "missions"


def _finite_vec(v: tuple[float, ...]) -> tuple[float, ...]:
    for i, x in enumerate(v):
        if not math.isfinite(x):
            raise ValueError(f"component {i} = {x}: must be a finite number")
    return v


def _ordered(v: tuple[float, float]) -> tuple[float, float]:
    if not v[1] > v[0]:
        raise ValueError(f"[{v[0]}, {v[1]}]: the upper end must be greater than the lower end")
    return v


Vec3 = Annotated[tuple[float, float, float], AfterValidator(_finite_vec)]
Vec2 = Annotated[tuple[float, float], AfterValidator(_finite_vec)]
Range = Annotated[tuple[float, float], AfterValidator(_finite_vec), AfterValidator(_ordered)]


# --------------------------------------------------------------------------- mission file
class StateSpec(_Strict):
    """A vehicle state in time: position and its first three time derivatives (W frame)."""

    position_m: Vec3
    velocity_m_s: Vec3 = (0.0, 0.0, 0.0)
    acceleration_m_s2: Vec3 = (0.0, 0.0, 0.0)
    jerk_m_s3: Vec3 | None = Field(None, description="null: free, varied by the planner (horizontal, as in the thesis)")


class CylinderObstacle(_Strict):
    """Vertical cylinder (the thesis' model of its 0.5 x 0.5 x 2 m box)."""

    type: Literal["cylinder"]
    center_m: Vec2 = Field(description="axis position (x, y)")
    radius_m: float = Field(gt=0)
    z_range_m: Range | None = Field(None, description="bottom and top; null: unbounded in height")


class BoxObstacle(_Strict):
    type: Literal["box"]
    center_m: Vec3
    size_m: Vec3 = Field(description="full edge lengths along its own axes")
    yaw_deg: float = Field(0.0, description="rotation about z, from North towards West")

    @model_validator(mode="after")
    def _positive(self):
        if min(self.size_m) <= 0:
            raise ValueError(f"size_m {list(self.size_m)}: every edge must be > 0")
        return self


class SphereObstacle(_Strict):
    type: Literal["sphere"]
    center_m: Vec3
    radius_m: float = Field(gt=0)


Obstacle = Annotated[Union[CylinderObstacle, BoxObstacle, SphereObstacle], Field(discriminator="type")]


class Bounds(_Strict):
    """The lab box the whole vehicle (a sphere of its radius) must stay in."""

    x_m: Range
    y_m: Range
    z_m: Range


class Limits(_Strict):
    max_tilt_deg: float | None = Field(None, gt=0, lt=90, description="roll and pitch limit; null: the vehicle's")
    thrust_min_fraction: float = Field(
        ge=0, lt=1, description="lowest total thrust, fraction of the maximum (> 0 keeps away from free fall)")
    thrust_max_fraction: float = Field(
        gt=0, le=1, description="highest total thrust, fraction of 4 K (pwm_max - pwm_min); < 1 leaves authority")

    @model_validator(mode="after")
    def _order(self):
        if not self.thrust_max_fraction > self.thrust_min_fraction:
            raise ValueError("thrust_max_fraction must be greater than thrust_min_fraction")
        return self


class Weights(_Strict):
    """Cost weights (thesis Fig. 67: 10 arrival time, 10 obstacle, 1 dynamics, 1 lab space)."""

    time: float = Field(ge=0)
    effort: float = Field(ge=0)
    clearance: float = Field(ge=0)
    attitude: float = Field(ge=0)
    thrust: float = Field(ge=0)
    bounds: float = Field(ge=0)
    speed_factor: float = Field(ge=0)
    separation: float = Field(ge=0)


class Scales(_Strict):
    """Violation that costs one weight unit, per constraint."""

    time_s: float = Field(gt=0)
    clearance_m: float = Field(gt=0)
    attitude_deg: float = Field(gt=0)
    thrust_n: float = Field(gt=0)
    bounds_m: float = Field(gt=0)
    speed_factor: float = Field(gt=0)
    separation_m: float = Field(gt=0)


class SearchMargins(_Strict):
    """Buffers the search demands beyond each limit, so that the coarse-node optimum also holds between nodes."""

    clearance_m: float = Field(ge=0)
    attitude_deg: float = Field(ge=0)
    thrust_n: float = Field(ge=0)
    bounds_m: float = Field(ge=0)
    separation_m: float = Field(ge=0)


class InitialGuess(_Strict):
    """Seeded/deterministic starting points for Nelder-Mead (internal normalised parameters, kernel.py)."""

    lambda_d2: list[float] = Field(min_length=1, description="d2 lambda/ds2 at both ends")
    lateral_offset_m: list[float] = Field(
        min_length=1, description="sideways offset of the middle of the path (m), each > 0 tried on both sides")
    forward_jerk: list[float] = Field(
        min_length=1, description="along-track d3r/ds3 per metre of straight distance, at both ends")
    snap_per_m: list[float] = Field(
        min_length=1, description="|d4r/ds4| per metre tried sideways at an end whose jerk is given (re-planning)")
    thesis_guess: bool = Field(
        description="also try appendix C's guess (0.015, 0.015, 0.1 @ 135 deg, 0.1 @ -135 deg, T_des/1000)")


class PlannerSettings(_Strict):
    nodes_search: int = Field(ge=8, description="tau nodes while searching")
    nodes_verify: int = Field(ge=8, description="tau nodes of the final cost (the thesis' N = 200)")
    max_starts: int = Field(ge=1, description="Nelder-Mead runs at most (best screened guesses, both sides)")
    stop_when_feasible: bool = Field(description="stop restarting once a run is feasible on the verify grid")
    max_evaluations: int = Field(ge=10, description="per Nelder-Mead run")
    xatol: float = Field(gt=0, description="Nelder-Mead tolerance on the normalised parameters")
    fatol: float = Field(gt=0, description="Nelder-Mead tolerance on the cost")
    simplex_step: list[float] = Field(min_length=7, max_length=7,
                                      description="initial simplex edge per internal parameter")
    simplex_step_snap: list[float] = Field(min_length=2, max_length=2,
                                           description="simplex edge of the snap magnitude and angle (given jerk)")
    simplex_step_lambda0: float = Field(gt=0, description="simplex edge of log lambda(0) scale (re-planning only)")
    min_speed_factor: float = Field(gt=0, description="smallest lambda allowed (time must advance)")
    weights: Weights
    scales: Scales
    search_margins: SearchMargins
    initial_guess: InitialGuess


class VehicleMission(_Strict):
    name: str = Field(min_length=1)
    start: StateSpec
    goal: StateSpec
    heading_deg: float = Field(0.0, description="constant heading psi (from North towards West) along the trajectory")
    desired_time_s: float | None = Field(None, gt=0, description="null: the mission's")


class IdvdMission(_Strict):
    """An IDVD mission file: ``kind: idvd``."""

    kind: Literal["idvd"]
    name: str = Field(min_length=1)
    description: str = ""
    desired_time_s: float = Field(gt=0, description="T_des, desired arrival time of each manoeuvre")
    arrival_tolerance_s: float = Field(gt=0, description="|t_f - T_des| allowed for a feasible plan")
    hover_before_s: float = Field(ge=0, description="hover at the start before the manoeuvre (the thesis: 20 s)")
    sample_rate_hz: float = Field(gt=0, description="rate of the output reference (the controller's 200 Hz)")
    vehicle_radius_m: float | None = Field(None, gt=0, description="null: the vehicle config's radius_m")
    clearance_margin_m: float = Field(ge=0, description="clearance from obstacles required beyond the vehicle radius")
    bounds: Bounds
    limits: Limits
    obstacles: list[Obstacle] = []
    vehicles: list[VehicleMission] = Field(min_length=1)
    min_separation_m: float | None = Field(None, gt=0,
                                           description="centre-to-centre distance between vehicles at every time")
    planner: PlannerSettings
    land_at_end: bool | None = Field(None, description="land once the plan is flown; null: the station's settings")

    @model_validator(mode="after")
    def _checks(self):
        names = [v.name for v in self.vehicles]
        if len(set(names)) != len(names):
            raise ValueError(f"vehicle names must be unique, got {names}")
        if len(self.vehicles) > 1 and self.min_separation_m is None:
            raise ValueError("min_separation_m is required when the mission has two or more vehicles")
        return self


def resolve_mission_path(mission: str | Path) -> Path:
    """A path to a file, or the name of a file in configs/missions/ (with or without .yaml)."""
    p = Path(mission)
    if p.is_file():
        return p
    for cand in (MISSION_DIR / str(mission), MISSION_DIR / f"{mission}.yaml"):
        if cand.is_file():
            return cand
    raise ConfigError(f"{mission}: no such mission file (looked in the current directory and {MISSION_DIR})")


def _read_mission_yaml(path: Path) -> dict:
    """read_yaml, with a YAML syntax error reduced to one line (where and what)."""
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as e:
        raise ConfigError(f"{path}: cannot read: {e.strerror or e}") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        what = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise ConfigError(f"{path}: not valid YAML{where}: {what}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return data


def load_mission(mission: str | Path) -> IdvdMission:
    """Load and validate an IDVD mission file; ConfigError names the file, field and reason."""
    path = resolve_mission_path(mission)
    data = _read_mission_yaml(path)
    kind = data.get("kind")
    if kind not in get_args(IdvdMission.model_fields["kind"].annotation):    # the model declares its kind
        raise ConfigError(f"{path}: field 'kind': {kind!r} is not an IDVD mission (expected 'idvd')")
    return validate(IdvdMission, data, path)


# --------------------------------------------------------------------------- numeric problem
@dataclass(frozen=True)
class MovingObstacle:
    """Another vehicle's planned centre positions (m, W) sampled every dt_s from t = 0 (same clock)."""

    name: str
    dt_s: float
    positions: np.ndarray  # (M, 3)
    min_separation_m: float


@dataclass(frozen=True)
class Problem:
    """Everything one vehicle's IDVD optimisation needs, in SI arrays.

    start/goal: (4, 3) position, velocity, acceleration, jerk in time (W frame);
    jerk_free: whether each end's jerk is varied (then its row 3 is ignored).
    """

    name: str
    start: np.ndarray
    goal: np.ndarray
    jerk_free: np.ndarray
    desired_time_s: float
    arrival_tolerance_s: float
    heading_rad: float
    gravity_m_s2: float
    mass_kg: float
    radius_m: float
    clearance_margin_m: float
    tilt_limit_rad: float
    thrust_min_n: float
    thrust_max_n: float
    bounds: np.ndarray  # (3, 2)
    obstacles: np.ndarray  # (K, ROW_LEN)
    obstacle_names: tuple[str, ...]
    settings: PlannerSettings
    sample_rate_hz: float
    others: tuple[MovingObstacle, ...] = field(default=())
    #: speed factor lambda and d lambda/ds at the start: 1 and 0, except when re-planning (replan.py),
    #: where they continue the old plan and their common scale is varied too
    start_lambda: float = 1.0
    start_dlambda_ds: float = 0.0
    vary_start_lambda: bool = False

    # ---- derived -------------------------------------------------------------
    @property
    def straight_distance_m(self) -> float:
        return float(np.linalg.norm(self.goal[0] - self.start[0]))

    @property
    def length_scale_m(self) -> float:
        """Scale of the normalised jerk parameters: the straight distance, at least 1 m (so a hover is well posed)."""
        return max(self.straight_distance_m, 1.0)

    def with_start(self, state: np.ndarray, desired_time_s: float, start_lambda: float = 1.0,
                   start_dlambda_ds: float = 0.0) -> "Problem":
        """The same goal from a new start state (4, 3) with its jerk given: what re-planning solves."""
        return replace(self, start=np.array(state, dtype=float), jerk_free=np.array([False, bool(self.jerk_free[1])]),
                       desired_time_s=float(desired_time_s), start_lambda=float(start_lambda),
                       start_dlambda_ds=float(start_dlambda_ds), vary_start_lambda=True)

    def with_others(self, others: tuple[MovingObstacle, ...]) -> "Problem":
        return replace(self, others=tuple(others))

    def kernel_inputs(self, search: bool = True) -> dict:
        """Arrays for kernel.evaluate; `search` adds the search buffers, False is the exact (final) check."""
        st = self.settings
        w, sc, mg = st.weights, st.scales, st.search_margins
        scal = np.zeros(K.N_SCAL)
        scal[K.S_T_DES] = self.desired_time_s
        scal[K.S_L_REF] = self.length_scale_m
        scal[K.S_G] = self.gravity_m_s2
        scal[K.S_MASS] = self.mass_kg
        scal[K.S_RADIUS] = self.radius_m
        scal[K.S_TILT] = self.tilt_limit_rad
        scal[K.S_THRUST_MIN] = self.thrust_min_n
        scal[K.S_THRUST_MAX] = self.thrust_max_n
        scal[K.S_LAM_MIN] = st.min_speed_factor
        scal[K.S_COS_PSI] = math.cos(self.heading_rad)
        scal[K.S_SIN_PSI] = math.sin(self.heading_rad)
        on = 1.0 if search else 0.0
        scal[K.S_MRG_CLEAR] = on * mg.clearance_m
        scal[K.S_MRG_TILT] = on * math.radians(mg.attitude_deg)
        scal[K.S_MRG_THRUST] = on * mg.thrust_n
        scal[K.S_MRG_BOUNDS] = on * mg.bounds_m
        scal[K.S_MRG_SEP] = on * mg.separation_m
        scal[K.S_W_TIME] = w.time
        scal[K.S_W_EFFORT] = w.effort
        scal[K.S_W_CLEAR] = w.clearance
        scal[K.S_W_ATT] = w.attitude
        scal[K.S_W_THRUST] = w.thrust
        scal[K.S_W_BOUNDS] = w.bounds
        scal[K.S_W_SPEED] = w.speed_factor
        scal[K.S_W_SEP] = w.separation
        scal[K.S_SC_TIME] = sc.time_s
        scal[K.S_SC_CLEAR] = sc.clearance_m
        scal[K.S_SC_ATT] = math.radians(sc.attitude_deg)
        scal[K.S_SC_THRUST] = sc.thrust_n
        scal[K.S_SC_BOUNDS] = sc.bounds_m
        scal[K.S_SC_SPEED] = sc.speed_factor
        scal[K.S_SC_SEP] = sc.separation_m
        # int |a|^2 dt of the order of a rest-to-rest move over L in T: (L/T^2)^2 T
        scal[K.S_EFFORT_REF] = self.length_scale_m**2 / self.desired_time_s**3
        scal[K.S_OBS_MARGIN] = self.clearance_margin_m
        scal[K.S_LAM0] = self.start_lambda
        scal[K.S_DLAM0] = self.start_dlambda_ds
        bc = np.stack([self.start, self.goal]).astype(float)
        if self.others:
            m = max(o.positions.shape[0] for o in self.others)
            others = np.zeros((len(self.others), m, 3))
            meta = np.zeros((len(self.others), 3))
            for i, o in enumerate(self.others):
                others[i, : o.positions.shape[0]] = o.positions
                meta[i] = (o.dt_s, o.min_separation_m, o.positions.shape[0])
        else:
            others = np.zeros((0, 1, 3))
            meta = np.zeros((0, 3))
        return dict(bc=bc, jerk_free=np.asarray(self.jerk_free, dtype=np.bool_), scal=scal,
                    obstacles=np.ascontiguousarray(self.obstacles.reshape(-1, ROW_LEN), dtype=float),
                    bounds=np.ascontiguousarray(self.bounds, dtype=float), others=others, others_meta=meta)


def _state_array(spec: StateSpec) -> tuple[np.ndarray, bool]:
    jerk = spec.jerk_m_s3 if spec.jerk_m_s3 is not None else (0.0, 0.0, 0.0)
    arr = np.array([spec.position_m, spec.velocity_m_s, spec.acceleration_m_s2, jerk], dtype=float)
    return arr, spec.jerk_m_s3 is None


def obstacle_rows(mission: IdvdMission) -> tuple[np.ndarray, tuple[str, ...]]:
    rows = []
    for ob in mission.obstacles:
        if isinstance(ob, CylinderObstacle):
            lo, hi = ob.z_range_m if ob.z_range_m is not None else (-math.inf, math.inf)
            rows.append(cylinder_row(ob.center_m[0], ob.center_m[1], ob.radius_m, lo, hi))
        elif isinstance(ob, BoxObstacle):
            rows.append(box_row(ob.center_m, ob.size_m, math.radians(ob.yaw_deg)))
        else:
            rows.append(sphere_row(ob.center_m, ob.radius_m))
    arr = np.array(rows, dtype=float).reshape(-1, ROW_LEN)
    names = tuple(f"obstacle {i} ({describe(r)})" for i, r in enumerate(arr))
    return arr, names


def max_total_thrust_n(vehicle: VehicleConfig) -> float:
    """All rotors at full command (the airframe's thrust curves), N."""
    return vehicle.airframe.max_thrust_n


def build_problem(mission: IdvdMission, vehicle: VehicleConfig, index: int = 0,
                  others: tuple[MovingObstacle, ...] = ()) -> Problem:
    """The numeric problem of `mission.vehicles[index]` on `vehicle` (a VehicleConfig)."""
    vm = mission.vehicles[index]
    start, free0 = _state_array(vm.start)
    goal, free1 = _state_array(vm.goal)
    rows, names = obstacle_rows(mission)
    tmax = max_total_thrust_n(vehicle)
    tilt = mission.limits.max_tilt_deg if mission.limits.max_tilt_deg is not None else vehicle.max_tilt_deg
    return Problem(
        name=vm.name, start=start, goal=goal, jerk_free=np.array([free0, free1]),
        desired_time_s=vm.desired_time_s or mission.desired_time_s,
        arrival_tolerance_s=mission.arrival_tolerance_s, heading_rad=math.radians(vm.heading_deg),
        gravity_m_s2=vehicle.gravity_m_s2, mass_kg=vehicle.mass_kg,
        radius_m=mission.vehicle_radius_m or vehicle.radius_m, clearance_margin_m=mission.clearance_margin_m,
        tilt_limit_rad=math.radians(tilt),
        thrust_min_n=mission.limits.thrust_min_fraction * tmax, thrust_max_n=mission.limits.thrust_max_fraction * tmax,
        bounds=np.array([mission.bounds.x_m, mission.bounds.y_m, mission.bounds.z_m], dtype=float),
        obstacles=rows, obstacle_names=names, settings=mission.planner, sample_rate_hz=mission.sample_rate_hz,
        others=tuple(others))
