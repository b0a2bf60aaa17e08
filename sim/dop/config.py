"""Typed configuration for the motion-capture DOP analysis (dop.md).

Two kinds of file, both under ``configs/cameras/``:

* a **camera file** (``aseil.yaml`` and its what-ifs): the sensor, the room, the
  flyable zone and every camera's pose -> :class:`CameraFileConfig`;
* the **analysis file** (``dop_analysis.yaml``): grids, heights, thresholds,
  the exchange scenario, figure levels and the placement optimizer's settings
  -> :class:`DopAnalysisConfig`.

Frame (choice, documented in the files too): every position is in the world
frame W of model.md (x North, y West, z Up, metres, origin on the floor at the
origin of the flight workspace).  The thesis' Table 6 is "in the frame of the
DOP plots"; we take that frame to be W, so a recording's ``mocap_*`` columns
can be analysed without a transform.

A camera file may start with ``extends: other.yaml`` (relative to itself): the
other file's top-level sections are used unless this file gives them.  Errors
are reported against the file the offending section came from, naming the
field and the reason (``sim.config.ConfigError``).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, ValidationError, field_validator, model_validator

from sim.config import CONFIG_DIR, ConfigError, _Strict, read_yaml, validate

CAMERA_DIR = CONFIG_DIR / "cameras"
DEFAULT_CAMERA_FILE = CAMERA_DIR / "aseil.yaml"
DEFAULT_ANALYSIS_FILE = CAMERA_DIR / "dop_analysis.yaml"

Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = tuple[Finite, Finite, Finite]
Range = tuple[Finite, Finite]


def _ordered(name: str, r: Range) -> Range:
    if not r[1] > r[0]:
        raise ValueError(f"{name} must be [low, high] with high > low, got {list(r)}")
    return r


# --------------------------------------------------------------------------- camera file
class SensorConfig(_Strict):
    """Camera intrinsics shared by every camera of a file."""

    model: str = "camera"
    hfov_deg: float = Field(gt=0, lt=180, description="full horizontal field of view, deg")
    vfov_deg: float = Field(gt=0, lt=180, description="full vertical field of view, deg")
    resolution_px: tuple[int, int] = Field(description="image width, height in pixels")
    subpixel_factor: float = Field(
        1.0, gt=0, description="bearing noise in pixels (1 = one pixel; marker centroiding reaches ~0.1)"
    )

    @field_validator("resolution_px")
    @classmethod
    def _positive_px(cls, v):
        if min(v) < 1:
            raise ValueError("both pixel counts must be >= 1")
        return v

    @property
    def pixel_angle_rad(self) -> float:
        """Angular size of one pixel, rad: geometric mean of the two axes (FOV / pixels)."""
        ph = math.radians(self.hfov_deg) / self.resolution_px[0]
        pv = math.radians(self.vfov_deg) / self.resolution_px[1]
        return math.sqrt(ph * pv)

    @property
    def sigma_rad(self) -> float:
        """1-sigma bearing noise of one camera, rad (pixel angle times the sub-pixel factor)."""
        return self.subpixel_factor * self.pixel_angle_rad


class RoomConfig(_Strict):
    """The room as an axis-aligned box in W: walls at x_m and y_m, floor z = 0."""

    x_m: Range
    y_m: Range
    ceiling_m: float = Field(gt=0, description="ceiling height above the floor, m")
    max_mount_height_m: float = Field(gt=0, description="highest usable camera mount, m")
    survey_tolerance_m: float = Field(
        0.0, ge=0, description="how far a surveyed camera position may lie outside the box, m"
    )

    @model_validator(mode="after")
    def _check(self):
        _ordered("x_m", self.x_m)
        _ordered("y_m", self.y_m)
        if self.max_mount_height_m > self.ceiling_m:
            raise ValueError("max_mount_height_m must not exceed ceiling_m")
        return self

    def contains(self, p: Vec3, tol: float = 0.0) -> bool:
        x, y, z = p
        return (
            self.x_m[0] - tol <= x <= self.x_m[1] + tol
            and self.y_m[0] - tol <= y <= self.y_m[1] + tol
            and -tol <= z <= self.ceiling_m + tol
        )


class ZoneConfig(_Strict):
    """The flyable zone: a horizontal rectangle in W and the heights the vehicle may use."""

    x_m: Range
    y_m: Range
    z_m: Range = Field(description="lowest and highest flight height, m")

    @model_validator(mode="after")
    def _check(self):
        _ordered("x_m", self.x_m)
        _ordered("y_m", self.y_m)
        _ordered("z_m", self.z_m)
        return self


class OrientationDeg(_Strict):
    """Optical axis by azimuth and elevation, then a roll about it (all degrees).

    yaw: azimuth of the optical axis from +x (North) toward +y (West);
    pitch: elevation of the optical axis, negative looks down;
    roll: rotation of the image about the optical axis (0 = image rows level).
    """

    yaw: float
    pitch: float = Field(ge=-90, le=90)
    roll: float = 0.0


class CameraEntry(_Strict):
    """One camera's pose: a position and exactly one way to orient it.

    Orientation (at most one of): ``aim_point_m`` (look at that point, image rows
    level), ``orientation_deg`` or ``rotation_world_from_camera`` (3x3, columns =
    camera x right, y down, z forward in W). Neither: the file's
    ``default_aim_point_m``. ``pan_offset_deg`` then turns the camera about its
    own image-vertical axis (positive toward the image's right): this is how
    the doubled-FOV what-if splits a pair left and right; ``tilt_offset_deg``
    after that turns it about its own image-horizontal axis (positive raises
    the optical axis), for an up/down split.
    """

    name: str
    position_m: Vec3
    aim_point_m: Vec3 | None = None
    orientation_deg: OrientationDeg | None = None
    rotation_world_from_camera: tuple[Vec3, Vec3, Vec3] | None = None
    pan_offset_deg: float = Field(0.0, ge=-180, le=180)
    tilt_offset_deg: float = Field(0.0, ge=-90, le=90)

    @model_validator(mode="after")
    def _one_orientation(self):
        given = [k for k in ("aim_point_m", "orientation_deg", "rotation_world_from_camera") if getattr(self, k) is not None]
        if len(given) > 1:
            raise ValueError(f"give at most one of aim_point_m, orientation_deg, rotation_world_from_camera (got {given})")
        if self.aim_point_m is not None and math.dist(self.aim_point_m, self.position_m) < 1e-6:
            raise ValueError("aim_point_m coincides with position_m")
        if self.rotation_world_from_camera is not None:
            r = self.rotation_world_from_camera
            for i in range(3):
                for j in range(3):
                    dot = sum(r[k][i] * r[k][j] for k in range(3))
                    if abs(dot - (1.0 if i == j else 0.0)) > 1e-6:
                        raise ValueError("rotation_world_from_camera must be orthonormal (R^T R = I)")
            det = (
                r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
                - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
                + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0])
            )
            if det < 0:
                raise ValueError("rotation_world_from_camera must be a rotation (det = +1)")
        return self


class CameraFileConfig(_Strict):
    """A camera set in a room: what ``qball dop --cameras FILE`` reads."""

    description: str = ""
    frame: Literal["W"] = Field("W", description="positions are in W: x North, y West, z Up, m")
    sensor: SensorConfig
    room: RoomConfig
    flyable_zone: ZoneConfig
    default_aim_point_m: Vec3 | None = None
    cameras: list[CameraEntry] = Field(min_length=1)

    @model_validator(mode="after")
    def _check(self):
        names = [c.name for c in self.cameras]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"camera names must be unique, repeated: {dup}")
        tol = self.room.survey_tolerance_m
        for i, c in enumerate(self.cameras):
            if not self.room.contains(c.position_m, tol):
                raise ValueError(f"cameras[{i}] ({c.name}) at {list(c.position_m)} lies outside the room (tolerance {tol} m)")
            no_orientation = c.aim_point_m is None and c.orientation_deg is None and c.rotation_world_from_camera is None
            if no_orientation and self.default_aim_point_m is None:
                raise ValueError(f"cameras[{i}] ({c.name}) has no orientation and there is no default_aim_point_m")
        z = self.flyable_zone
        if not (self.room.x_m[0] <= z.x_m[0] and z.x_m[1] <= self.room.x_m[1]
                and self.room.y_m[0] <= z.y_m[0] and z.y_m[1] <= self.room.y_m[1]
                and z.z_m[1] <= self.room.ceiling_m):
            raise ValueError("flyable_zone must lie inside the room")
        return self


# --------------------------------------------------------------------------- analysis file
class MinCameras(_Strict):
    pseudorange: int = Field(3, ge=3, description="thesis: >= 3 cameras or the point is untracked")
    bearing: int = Field(2, ge=2, description="two bearings fix a point")


class MapSettings(_Strict):
    grid_points: int = Field(ge=2, description="points per axis of the horizontal map grid over the room")
    zone_spacing_m: float = Field(gt=0, description="sample spacing of the zone statistics grid, m")
    heights_m: list[float] = Field(min_length=1, description="default map heights, m")
    extra_heights_m: list[float] = Field(default_factory=list, description="'higher ceiling' heights (thesis Fig. 37), m")
    singular_rcond: float = Field(gt=0, lt=1, description="det(H^T H) / (trace/3)^3 below this counts as singular")


class ExchangeConfig(_Strict):
    """Two Qballs exchanging places around a spherical obstacle (thesis Fig. 39); see sim.dop.exchange."""

    start_a_m: Vec3 = Field(description="Qball A's start = Qball B's end, m")
    start_b_m: Vec3 = Field(description="Qball B's start = Qball A's end, m")
    peak_height_m: float = Field(gt=0, description="height at mid-path, m (thesis: 2.8)")
    lateral_offset_m: float = Field(gt=0, description="sideways bulge at mid-path, A to one side, B to the other, m")
    obstacle_centre_m: Vec3
    obstacle_radius_m: float = Field(gt=0)
    vehicle_radius_m: float = Field(gt=0, description="Qball radius including the cage, m")
    duration_s: float = Field(gt=0)
    rate_hz: float = Field(gt=0)


class FigureSettings(_Strict):
    dpi: int = Field(110, ge=30)
    dop_levels: list[float] = Field(min_length=1, description="isoline levels of the DOP maps")
    sigma_levels_mm: list[float] = Field(min_length=1, description="isoline levels of the bearing model's sigma, mm")


class MountSettings(_Strict):
    wall_spacing_m: float = Field(gt=0, description="spacing of candidate mounts along each wall, m")
    wall_heights_m: list[float] = Field(min_length=1, description="mount heights on the walls, m")
    wall_inset_m: float = Field(ge=0, description="mount distance from the wall plane, m")
    corner_clearance_m: float = Field(ge=0, description="no mount closer than this to a corner, m")
    ceiling_spacing_m: float = Field(0.0, ge=0, description="ceiling mount grid spacing, m; 0 disables ceiling mounts")
    ceiling_drop_m: float = Field(ge=0, description="ceiling mounts hang this far below max_mount_height_m, m")


class AimSettings(_Strict):
    grid: tuple[int, int] = Field(description="aim points per axis over the flyable zone (x, y)")
    heights_m: list[float] = Field(min_length=1, description="heights of the aim points, m")


class RefineSettings(_Strict):
    exchange_sweeps: int = Field(ge=0, description="sweeps of 'take a camera out, put back the best free candidate'")
    yaw_step_deg: float = Field(gt=0)
    pitch_step_deg: float = Field(gt=0)
    min_step_deg: float = Field(gt=0, description="stop halving the steps below this, deg")
    neighbour_radius_m: float = Field(gt=0, description="a camera may move to a mount within this distance on the same surface, m")
    max_sweeps: int = Field(ge=0)
    max_evaluations: int = Field(ge=0, description="deterministic work bound of the refinement")


class PlacementSettings(_Strict):
    """The placement optimizer's objective and search (sim.dop.placement)."""

    sample_heights_m: list[float] = Field(min_length=1, description="heights at which the flyable zone is sampled, m")
    sample_spacing_m: float = Field(gt=0, description="horizontal sample spacing, m")
    min_cameras: int = Field(3, ge=3)
    pdop_percentile: float = Field(95.0, gt=0, le=100, description="secondary objective: this percentile of PDOP over tracked samples")
    mounts: MountSettings
    aims: AimSettings
    refine: RefineSettings
    seed: int = Field(ge=0, description="seeds the refinement's visiting order")
    max_seconds: float = Field(gt=0, description="safety time limit; the work bounds above normally stop first")


class DopAnalysisConfig(_Strict):
    min_cameras: MinCameras = MinCameras()
    map: MapSettings
    exchange: ExchangeConfig
    figures: FigureSettings
    placement: PlacementSettings


# --------------------------------------------------------------------------- loading
def _resolve_extends(path: Path, depth: int = 0) -> tuple[dict, dict[str, Path]]:
    """Read a camera file, merging an ``extends:`` base; return data and each section's origin file."""
    if depth > 8:
        raise ConfigError(f"{path}: 'extends' nests too deeply (a cycle?)")
    data = read_yaml(path)
    origin = {k: path for k in data}
    base_name = data.pop("extends", None)
    origin.pop("extends", None)
    if base_name is None:
        return data, origin
    if not isinstance(base_name, str):
        raise ConfigError(f"{path}: field 'extends': must be a file name")
    base, base_origin = _resolve_extends((path.parent / base_name).resolve(), depth + 1)
    merged = {**base, **data}
    return merged, {**base_origin, **origin}


def load_camera_file(path: str | Path | None = None) -> CameraFileConfig:
    """Load and validate a camera file (default ``configs/cameras/aseil.yaml``)."""
    path = Path(path) if path is not None else DEFAULT_CAMERA_FILE
    data, origin = _resolve_extends(path)
    try:
        return CameraFileConfig.model_validate(data)
    except ValidationError as e:
        lines = []
        for err in e.errors():
            loc = [str(p) for p in err["loc"]]
            src = origin.get(loc[0], path) if loc else path
            msg = err["msg"].removeprefix("Value error, ")
            lines.append(f"{src}: field '{'.'.join(loc) or '(root)'}': {msg}")
        raise ConfigError("\n".join(lines)) from None


def load_analysis(path: str | Path | None = None) -> DopAnalysisConfig:
    """Load and validate the analysis settings (default ``configs/cameras/dop_analysis.yaml``)."""
    path = Path(path) if path is not None else DEFAULT_ANALYSIS_FILE
    return validate(DopAnalysisConfig, read_yaml(path), path)
