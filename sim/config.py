"""Typed configuration: vehicle, sensors and environment, loaded from `configs/`.

Every number the physics uses lives in a YAML file under `configs/` and is
validated here; a bad value fails at load time with a message naming the file,
the field and the reason (``ConfigError``).  Units are in the field names.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Literal, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"

class ConfigError(ValueError):
    """A configuration file that cannot be used; the message names file, field and reason."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


# --------------------------------------------------------------------------- vehicle
class MotorConfig(_Strict):
    """One rotor's actuator: first-order lag on the PWM duty above idle (model.md eq. 20-21)."""

    thrust_gain_n: float = Field(gt=0, description="K: thrust per unit PWM duty above idle, N")
    bandwidth_rad_s: float = Field(gt=0, description="omega: motor lag bandwidth, rad/s")
    torque_gain_nm: float = Field(gt=0, description="K_yaw: reaction torque per unit duty above idle, N m")


class VehicleConfig(_Strict):
    """Rigid body, rotors and PWM range of the Qball-X4 (Table 4 of the thesis)."""

    name: str = "qball_x4"
    mass_kg: float = Field(gt=0)
    jxx_kgm2: float = Field(gt=0)
    jyy_kgm2: float = Field(gt=0)
    jzz_kgm2: float = Field(gt=0)
    arm_length_m: float = Field(gt=0, description="l: rotor distance from the CG")
    gravity_m_s2: float = Field(gt=0)
    pwm_min: float = Field(ge=0, le=1, description="idle duty (1 ms of a 20 ms period)")
    pwm_max: float = Field(ge=0, le=1, description="full duty (2 ms of a 20 ms period)")
    motors: list[MotorConfig] = Field(min_length=4, max_length=4, description="rotor 1 rear, 2 front, 3 left, 4 right")
    rotor_plane_height_m: float = Field(ge=0, description="rotor plane above the floor when z = 0")
    radius_m: float = Field(gt=0, description="vehicle radius including the cage, for clearance")
    max_tilt_deg: float = Field(gt=0, lt=90)

    @model_validator(mode="after")
    def _pwm_order(self):
        if not self.pwm_max > self.pwm_min:
            raise ValueError(f"pwm_max ({self.pwm_max}) must be greater than pwm_min ({self.pwm_min})")
        return self

    @property
    def hover_duty_above_idle(self) -> float:
        """u_i - idle at hover: m g / (4 K), using the mean rotor gain."""
        k = sum(m.thrust_gain_n for m in self.motors) / 4.0
        return self.mass_kg * self.gravity_m_s2 / (4.0 * k)


# --------------------------------------------------------------------------- battery
class BatteryConfig(_Strict):
    """Pack voltage falls linearly with the energy drawn; electrical power from momentum theory."""

    v_full_v: float = Field(gt=0, description="open-circuit voltage when full")
    v_empty_v: float = Field(gt=0, description="voltage when the usable energy is spent")
    v_reference_v: float = Field(gt=0, description="voltage at which K was measured (11.1 V)")
    energy_j: float = Field(gt=0, description="usable energy of the pack(s), J")
    power_coeff_w_per_n15: float = Field(ge=0, description="electrical power per rotor = c * F^1.5, W / N^1.5")
    power_idle_w: float = Field(ge=0, description="electronics power, W")

    @model_validator(mode="after")
    def _order(self):
        if not self.v_full_v > self.v_empty_v:
            raise ValueError("v_full_v must be greater than v_empty_v")
        return self


# --------------------------------------------------------------------------- environment
class GroundEffect(_Strict):
    enabled: bool = False
    radius_m: float = Field(0.13, gt=0, description="R of 1/(1-(R/4h)^2)")


class BodyDrag(_Strict):
    enabled: bool = False
    kxy: float = Field(0.0, ge=0, description="N per m/s, horizontal")
    kz: float = Field(0.0, ge=0, description="N per m/s, vertical")


class Wind(_Strict):
    enabled: bool = False
    fx_n: float = 0.0
    fy_n: float = 0.0
    gust_std_n: float = Field(0.0, ge=0, description="std of the gust force per horizontal axis, N")
    gust_time_constant_s: float = Field(1.0, gt=0, description="correlation time of the gusts (first-order Gauss-Markov)")


class MassError(_Strict):
    enabled: bool = False
    mass_kg: float = Field(1.4, gt=0)


class InertiaError(_Strict):
    enabled: bool = False
    jxx: float = Field(0.03, gt=0)
    jyy: float = Field(0.03, gt=0)
    jzz: float = Field(0.04, gt=0)


class MotorGainMismatch(_Strict):
    enabled: bool = False
    d: list[float] = Field(default_factory=lambda: [0.0] * 4, min_length=4, max_length=4)

    @field_validator("d")
    @classmethod
    def _gt_minus_one(cls, v):
        for i, x in enumerate(v):
            if not (math.isfinite(x) and x > -1):
                raise ValueError(f"d[{i}] = {x}: must be finite and > -1")
        return v


class MotorLagMismatch(_Strict):
    enabled: bool = False
    omega_rad_s: list[float] = Field(default_factory=lambda: [15.0] * 4, min_length=4, max_length=4)

    @field_validator("omega_rad_s")
    @classmethod
    def _positive(cls, v):
        for i, x in enumerate(v):
            if not (math.isfinite(x) and x > 0):
                raise ValueError(f"omega_rad_s[{i}] = {x}: must be finite and > 0")
        return v


class BatterySag(_Strict):
    enabled: bool = False
    exponent: float = Field(1.0, ge=0)


class CgOffset(_Strict):
    enabled: bool = False
    dx_m: float = 0.0
    dy_m: float = 0.0


class IdleOffset(_Strict):
    enabled: bool = False
    idle: float = Field(0.05, ge=0, le=1)


class EnvironmentConfig(_Strict):
    """Hidden physics the thesis model leaves out; each is the canonical model of diagnosis.md. All off by default."""

    ground_effect: GroundEffect = GroundEffect()
    body_drag: BodyDrag = BodyDrag()
    wind: Wind = Wind()
    mass_error: MassError = MassError()
    inertia_error: InertiaError = InertiaError()
    motor_gain_mismatch: MotorGainMismatch = MotorGainMismatch()
    motor_lag_mismatch: MotorLagMismatch = MotorLagMismatch()
    battery_sag: BatterySag = BatterySag()
    cg_offset: CgOffset = CgOffset()
    idle_offset: IdleOffset = IdleOffset()


# --------------------------------------------------------------------------- sensors
class ImuConfig(_Strict):
    accel_lsb_m_s2: float = Field(gt=0, description="accelerometer resolution (3.33 mg/LSB)")
    accel_noise_std_m_s2: float = Field(ge=0)
    accel_bias_m_s2: list[float] = Field(default_factory=lambda: [0.0] * 3, min_length=3, max_length=3)
    gyro_lsb_rad_s: float = Field(gt=0, description="gyro resolution (0.0125 deg/s/LSB)")
    gyro_range_rad_s: float = Field(gt=0, description="gyro full scale (+-75 deg/s)")
    gyro_noise_std_rad_s: float = Field(ge=0)
    gyro_bias_rad_s: list[float] = Field(default_factory=lambda: [0.0] * 3, min_length=3, max_length=3)


class MagConfig(_Strict):
    heading_noise_std_rad: float = Field(ge=0)
    heading_bias_rad: float = 0.0


class SonarConfig(_Strict):
    resolution_m: float = Field(gt=0)
    min_range_m: float = Field(ge=0, description="below this the sonar reads min_range_m")
    max_range_m: float = Field(gt=0)
    noise_std_m: float = Field(ge=0, description="noise std at zero height")
    noise_growth_per_m: float = Field(ge=0, description="extra std per metre of height")
    mount_offset_m: float = Field(0.0, description="sonar reads z + mount_offset_m")


class MocapConfig(_Strict):
    rate_hz: float = Field(gt=0)
    latency_s: float = Field(ge=0)
    position_noise_std_m: float = Field(ge=0)
    attitude_noise_std_rad: float = Field(ge=0)
    height_scale: float = Field(1.0, gt=0, description="mocap_z = scale * z + offset (thesis' Optitrack height error)")
    height_offset_m: float = 0.0
    dropout_rate_hz: float = Field(0.0, ge=0, description="mean rate of tracking losses")
    dropout_duration_s: float = Field(0.1, ge=0, description="mean length of a tracking loss")


class BatterySensorConfig(_Strict):
    noise_std_v: float = Field(ge=0)


class SensorConfig(_Strict):
    imu: ImuConfig
    magnetometer: MagConfig
    sonar: SonarConfig
    mocap: MocapConfig
    battery: BatterySensorConfig
    noise: bool = True

    @model_validator(mode="after")
    def _ranges(self):
        if not self.sonar.max_range_m > self.sonar.min_range_m:
            raise ValueError("sonar.max_range_m must be greater than sonar.min_range_m")
        return self


class SimSettings(_Strict):
    dt_s: float = Field(0.005, gt=0, le=0.05)
    integrator: Literal["euler", "rk4"] = "rk4"
    kinematics: Literal["quaternion", "thesis"] = "quaternion"


class SimConfig(_Strict):
    """Everything one simulated vehicle needs; what `--config FILE` points at."""

    vehicle: VehicleConfig
    battery: BatteryConfig
    sensors: SensorConfig
    environment: EnvironmentConfig = EnvironmentConfig()
    settings: SimSettings = SimSettings()


# --------------------------------------------------------------------------- loading
M = TypeVar("M", bound=BaseModel)


def _format_errors(path: Path, err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        field = ".".join(str(p) for p in e["loc"]) or "(root)"
        msg = e["msg"].removeprefix("Value error, ")
        lines.append(f"{path}: field '{field}': {msg}")
    return "\n".join(lines)


def read_yaml(path: str | Path) -> dict:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise ConfigError(f"{path}: cannot read: {e.strerror or e}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return data


def validate(model: type[M], data: dict, source: str | Path = "<data>") -> M:
    """Validate a dict into `model`, raising ConfigError naming source, field and reason."""
    try:
        return model.model_validate(data)
    except ValidationError as e:
        raise ConfigError(_format_errors(Path(str(source)), e)) from None


def load(model: type[M], path: str | Path) -> M:
    return validate(model, read_yaml(path), path)


def load_sim_config(path: str | Path | None = None) -> SimConfig:
    """Load a simulation config (default: `configs/sim/default.yaml`).

    A top-level section may be `{include: relative/path.yaml}`; an error in it is
    reported against the included file.
    """
    path = Path(path) if path is not None else CONFIG_DIR / "sim" / "default.yaml"
    data = read_yaml(path)
    origin: dict[str, Path] = {}
    for key, value in list(data.items()):
        if isinstance(value, dict) and set(value) == {"include"}:
            inc = (path.parent / str(value["include"])).resolve()
            data[key] = read_yaml(inc)
            origin[key] = inc
    try:
        return SimConfig.model_validate(data)
    except ValidationError as e:
        lines = []
        for err in e.errors():
            loc = [str(p) for p in err["loc"]]
            src = path
            if loc and loc[0] in origin:
                src, loc = origin[loc[0]], loc[1:]
            msg = err["msg"].removeprefix("Value error, ")
            lines.append(f"{src}: field '{'.'.join(loc) or '(root)'}': {msg}")
        raise ConfigError("\n".join(lines)) from None
