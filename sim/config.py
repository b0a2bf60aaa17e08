"""Typed configuration: vehicle, sensors and environment, loaded from `configs/`.

Every number the physics uses lives in a YAML file under `configs/` and is
validated here; a bad value fails at load time with a message naming the file,
the field and the reason (``ConfigError``).  Units are in the field names.
"""
from __future__ import annotations

import math
import re
from functools import cached_property
from pathlib import Path
from typing import Literal, TypeVar

import numpy as np
import yaml
from pydantic import BaseModel, Field, ValidationError, create_model, model_validator

from sim.airframe import MAX_ROTORS, POLY_TERMS, SPIN_SIGN, Airframe, poly_eval
from sim.effects import REGISTRY, Quantities
from sim.effects.discovered import DiscoveredTerm
from sim.schema import Strict

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"

class ConfigError(ValueError):
    """A configuration file that cannot be used; the message names file, field and reason."""


_Strict = Strict      # the name the config modules import


# --------------------------------------------------------------------------- vehicle
SENSOR_KINDS = ("imu", "magnetometer", "sonar", "mocap", "battery")


class RotorConfig(_Strict):
    """One rotor: where it is, which way it spins, what its motor state gives (sim/airframe.py).

    v is the command above idle after the motor's first-order lag (model.md eq. 20-21), in
    the vehicle's native command unit; thrust and torque are polynomials in v.
    """

    name: str = ""
    position_m: list[float] = Field(min_length=3, max_length=3, description="hub in B (x forward, y left, z up), m")
    spin: Literal["ccw", "cw"] = Field(description="seen from above; the reaction torque on the body is opposite")
    thrust_n: list[float] = Field(min_length=1, max_length=POLY_TERMS,
                                  description="F = sum c_k v^k, ascending powers, N")
    torque_nm: list[float] = Field(min_length=1, max_length=POLY_TERMS,
                                   description="reaction torque magnitude tau = sum c_k v^k, N m")
    bandwidth_rad_s: float = Field(gt=0, description="omega = 1 / motor time constant, rad/s")
    log_name: str | None = Field(None, min_length=1, description="this rotor's motor in flight logs (sim/readers/), "
                                 "e.g. 'm1' for Crazyflie motor.m1 / pwm.m1_pwm, 'motor1' or 'output1' for PX4")


class LogMixer(_Strict):
    """How the vehicle's firmware turns its controller outputs into motor commands (its mixer, as written).

    For logs that carry the controller's outputs but not the motor commands (CrazyPAD's controller
    logs): rotor i's command is `sum_k rotors[i][k] * inputs[k]`, limited to [0, pwm_max] as the firmware
    limits it.  This is the firmware's own mixer, not the one sim/airframe.py derives.
    """

    inputs: list[str] = Field(min_length=1, description="log variables, e.g. controller.cmd_thrust")
    rotors: list[list[float]] = Field(min_length=1, description="per rotor, one coefficient per input")
    source: str = Field("", description="where the mixer is written down")


class VehicleConfig(_Strict):
    """Rigid body, rotors and command range of one airframe (Qball-X4: Table 4 of the thesis)."""

    name: str = "qball_x4"
    mass_kg: float = Field(gt=0)
    jxx_kgm2: float = Field(gt=0)
    jyy_kgm2: float = Field(gt=0)
    jzz_kgm2: float = Field(gt=0)
    gravity_m_s2: float = Field(gt=0)
    pwm_min: float = Field(ge=0, description="lowest motor command, native unit (Qball: duty, 1 ms of 20 ms)")
    pwm_max: float = Field(ge=0, description="highest motor command, native unit (Qball: 2 ms of 20 ms)")
    idle: float | None = Field(None, ge=0, description="command at which thrust starts (default pwm_min)")
    command_unit: str = "PWM duty"
    rotors: list[RotorConfig] = Field(min_length=4, max_length=MAX_ROTORS)
    rotor_plane_height_m: float = Field(ge=0, description="rotor plane above the floor when z = 0")
    radius_m: float = Field(gt=0, description="vehicle radius including the cage, for clearance")
    max_tilt_deg: float = Field(gt=0, lt=90)
    drag_xy_n_per_m_s: float = Field(0.0, ge=0, description="the vehicle's own body drag, horizontal (calibrated)")
    drag_z_n_per_m_s: float = Field(0.0, ge=0, description="... vertical")
    drag_height_m: float = Field(0.0, ge=0, le=0.5, description=(
        "height above the CG at which that drag acts, m: a quadrotor's drag is mostly rotor drag, which acts "
        "at the rotor hubs, so it also gives a moment (0: at the CG, no moment)"))
    sensors: list[Literal[SENSOR_KINDS]] = Field(default_factory=lambda: list(SENSOR_KINDS),
                                                 description="what the vehicle carries")
    battery_file: str | None = Field(None, description="its battery config, relative to the vehicle file")
    sensors_file: str | None = Field(None, description="its sensor models, relative to the vehicle file")
    gains_file: str | None = Field(None, description="gains that fly it, relative to the vehicle file")
    log_mixer: LogMixer | None = Field(None, description="the firmware's mixer, to read logs without motor commands")
    discovered: list[DiscoveredTerm] = Field(default_factory=list, description="physics the vocabulary lacks, named "
                                             "by `qball calibrate`'s discovery stage (sim/effects/discovered.py)")

    @model_validator(mode="after")
    def _consistent(self):
        if not self.pwm_max > self.pwm_min:
            raise ValueError(f"pwm_max ({self.pwm_max}) must be greater than pwm_min ({self.pwm_min})")
        span = self.pwm_max - self.pwm_min
        # thrust may start a little below the lowest command (a calibrated ESC end point): then the motors
        # already push at pwm_min
        if not self.pwm_min - 0.5 * span <= self.idle_command < self.pwm_max:
            raise ValueError(f"idle: {self.idle} must lie in [pwm_min - (pwm_max - pwm_min) / 2, pwm_max)")
        af = self.airframe
        if not np.all(np.isfinite(af.hover_state)):
            raise ValueError(f"rotors: at full command they give {af.max_thrust_n:.4g} N, less than the weight "
                             f"{self.mass_kg * self.gravity_m_s2:.4g} N")
        try:
            af.mixer
        except ValueError as e:
            raise ValueError(f"rotors: {e}") from None
        if self.log_mixer is not None:
            lm = self.log_mixer
            if len(lm.rotors) != self.n_rotors:
                raise ValueError(f"log_mixer.rotors: {len(lm.rotors)} rows for {self.n_rotors} rotors")
            for i, row in enumerate(lm.rotors):
                if len(row) != len(lm.inputs):
                    raise ValueError(f"log_mixer.rotors.{i}: {len(row)} coefficients for {len(lm.inputs)} inputs")
        for i, r in enumerate(self.rotors):
            v = np.linspace(0.0, af.command_span, 65)
            for what, c in (("thrust_n", r.thrust_n), ("torque_nm", r.torque_nm)):
                f = poly_eval(c, v)
                if np.any(f < -1e-12) or np.any(np.diff(f) < -1e-12 * max(1.0, float(np.abs(f).max()))):
                    raise ValueError(f"rotors.{i}.{what}: must be >= 0 and non-decreasing over the command range")
        return self

    @property
    def idle_command(self) -> float:
        return self.pwm_min if self.idle is None else self.idle

    @cached_property
    def airframe(self) -> Airframe:
        """Geometry, allocation and mixer derived from the rotors (sim/airframe.py)."""
        def pad(c):
            return list(c) + [0.0] * (POLY_TERMS - len(c))
        return Airframe(position_m=np.array([r.position_m for r in self.rotors], float),
                        spin=np.array([SPIN_SIGN[r.spin] for r in self.rotors]),
                        thrust_poly=np.array([pad(r.thrust_n) for r in self.rotors], float),
                        torque_poly=np.array([pad(r.torque_nm) for r in self.rotors], float),
                        bandwidth_rad_s=np.array([r.bandwidth_rad_s for r in self.rotors], float),
                        mass_kg=self.mass_kg, gravity_m_s2=self.gravity_m_s2,
                        command_span=self.pwm_max - self.idle_command)

    @property
    def n_rotors(self) -> int:
        return len(self.rotors)

    @property
    def has_sonar(self) -> bool:
        return "sonar" in self.sensors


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
# Hidden physics the thesis model leaves out: one entry per physics effect of the registry (sim/effects/),
# each the canonical model of diagnosis.md; all off by default.
class AeroConfig(_Strict):
    """Aerodynamics the diagnosis vocabulary has no word for (the open-world proof, configs/diagnosis/generator.yaml).

    flap_damping: rotor flapping, a moment -k_i T omega_i on each body axis (N m s/rad per N of total thrust);
    hub_drag: each rotor's in-plane H-force -k F_i v_hub, v_hub the hub's velocity in B (v_B + omega x r_i).
    """

    flap_damping_nms_per_rad_per_n: list[float] = Field(default_factory=lambda: [0.0] * 3, min_length=3,
                                                          max_length=3)
    hub_drag_per_m_s: float = Field(0.0, ge=0)

    @model_validator(mode="after")
    def _damping(self):
        if any(k < 0 for k in self.flap_damping_nms_per_rad_per_n):
            raise ValueError("flap_damping_nms_per_rad_per_n: must be >= 0 (a damping moment)")
        return self


EnvironmentConfig = create_model(
    "EnvironmentConfig", __base__=_Strict, aero=(AeroConfig, AeroConfig()),
    **{e.name: (e.config, e.config()) for e in REGISTRY.values() if e.config is not None})


# --------------------------------------------------------------------------- sensors
class ImuConfig(_Strict):
    accel_lsb_m_s2: float = Field(gt=0, description="accelerometer resolution (3.33 mg/LSB)")
    accel_noise_std_m_s2: float = Field(ge=0)
    accel_bias_m_s2: list[float] = Field(default_factory=lambda: [0.0] * 3, min_length=3, max_length=3)
    gyro_lsb_rad_s: float = Field(gt=0, description="gyro resolution (0.0125 deg/s/LSB)")
    gyro_range_rad_s: float = Field(gt=0, description="gyro full scale (+-75 deg/s)")
    gyro_noise_std_rad_s: float = Field(ge=0)
    gyro_bias_rad_s: list[float] = Field(default_factory=lambda: [0.0] * 3, min_length=3, max_length=3)
    gyro_lowpass_s: float = Field(0.0, ge=0, le=0.2, description="first-order low-pass time constant of the gyro "
                                  "(its onboard filter), s; 0: none")
    accel_lowpass_s: float = Field(0.0, ge=0, le=0.2, description="... of the accelerometer, s")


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

    @model_validator(mode="after")
    def _effects_fit_the_vehicle(self):
        """Every enabled effect's per-rotor values match the rotor count (sim/vehicle.py applies them)."""
        n, q = self.vehicle.n_rotors, Quantities.nominal(self)
        for name, eff in REGISTRY.items():
            entry = getattr(self.environment, name, None) if eff.config is not None else None
            if entry is None or not entry.enabled:
                continue
            try:
                eff.apply(eff.from_config(entry, self), q)
            except ValueError:
                q.rotor_gain = q.rotor_bandwidth_rad_s = np.zeros(0)
            if len(q.rotor_gain) != n or len(q.rotor_bandwidth_rad_s) != n:
                raise ValueError(f"environment.{name}: its per-rotor values do not match the vehicle's {n} rotors")
        return self


# --------------------------------------------------------------------------- loading
M = TypeVar("M", bound=BaseModel)


def _field_and_message(loc, msg: str) -> tuple[str, str]:
    """A model-level check says 'field.path: reason'; report it at that field."""
    msg = msg.removeprefix("Value error, ")
    m = re.match(r"([A-Za-z_][\w.]*): (.*)", msg, flags=re.S)
    if m and (not loc or loc[-1] != m.group(1).split(".")[0]):
        loc = list(loc) + m.group(1).split(".")
        msg = m.group(2)
    return ".".join(str(p) for p in loc) or "(root)", msg


def _format_errors(path: Path, err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        field, msg = _field_and_message(e["loc"], e["msg"])
        lines.append(f"{path}: field '{field}': {msg}")
    return "\n".join(lines)


def read_yaml(path: str | Path) -> dict:
    # bounded (no aliases, depth, size), one-line errors naming file, line and column: sim/safeyaml.py
    from sim.safeyaml import YamlError, load_file

    path = Path(path)
    try:
        data = load_file(path)
    except YamlError as e:
        raise ConfigError(f"{path}: not valid YAML: {e.where}{e.reason}" if e.line is not None else str(e)) from None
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


def merge_patch(base: dict, patch: dict) -> dict:
    """base with patch merged in, nested mappings key by key (neither is modified)."""
    out = dict(base)
    for k, v in patch.items():
        out[k] = merge_patch(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def apply_overrides(model, patch: dict, source: str):
    """A copy of a config model with a nested patch applied, validated again."""
    if not patch:
        return model
    return validate(type(model), merge_patch(model.model_dump(), patch), source)


VEHICLE_FILE_KEYS = ("battery_file", "sensors_file", "gains_file")


def read_vehicle_yaml(path: str | Path) -> dict:
    """A vehicle file's mapping with its battery/sensors/gains references made absolute.

    A reference is relative to the vehicle file, else to `configs/vehicle/` (so a copy of a
    shipped vehicle file, edited elsewhere, still finds the shipped battery, sensors and gains).
    """
    path = Path(path)
    data = read_yaml(path)
    for key in VEHICLE_FILE_KEYS:
        ref = data.get(key)
        if isinstance(ref, str):
            cands = [(path.parent / ref).resolve(), (CONFIG_DIR / "vehicle" / ref).resolve()]
            found = next((c for c in cands if c.is_file()), None)
            if found is None:
                raise ConfigError(f"{path}: field '{key}': no file {ref} next to it or in {CONFIG_DIR / 'vehicle'}")
            data[key] = str(found)
    return data


def load_vehicle(path: str | Path) -> VehicleConfig:
    return validate(VehicleConfig, read_vehicle_yaml(path), path)


def load_sim_config(path: str | Path | None = None, vehicle: str | Path | None = None) -> SimConfig:
    """Load a simulation config (default: `configs/sim/default.yaml`), optionally flying another vehicle file.

    A top-level section may be `{include: relative/path.yaml}`; an error in it is
    reported against the included file.  `battery` and `sensors` default to the
    vehicle file's `battery_file` and `sensors_file`; `vehicle` replaces the
    config's vehicle (and, with it, those two unless the config sets them itself
    without an include of the default vehicle's).
    """
    path = Path(path) if path is not None else CONFIG_DIR / "sim" / "default.yaml"
    data = read_yaml(path)
    origin: dict[str, Path] = {}
    for key, value in list(data.items()):
        if isinstance(value, dict) and set(value) == {"include"}:
            inc = (path.parent / str(value["include"])).resolve()
            data[key] = read_vehicle_yaml(inc) if key == "vehicle" else read_yaml(inc)
            origin[key] = inc
    if vehicle is not None:
        data["vehicle"] = read_vehicle_yaml(vehicle)
        origin["vehicle"] = Path(vehicle)
        for key in ("battery", "sensors"):
            if key in origin:            # the default vehicle's include: the new vehicle brings its own
                data.pop(key)
                origin.pop(key)
    veh = data.get("vehicle")
    if isinstance(veh, dict):
        for key in ("battery", "sensors"):
            ref = veh.get(f"{key}_file")
            if key not in data and isinstance(ref, str):
                data[key] = read_yaml(ref)
                origin[key] = Path(ref)
    try:
        return SimConfig.model_validate(data)
    except ValidationError as e:
        lines = []
        for err in e.errors():
            loc = [str(p) for p in err["loc"]]
            src = path
            if loc and loc[0] in origin:
                src, loc = origin[loc[0]], loc[1:]
            field, msg = _field_and_message(loc, err["msg"])
            lines.append(f"{src}: field '{field}': {msg}")
        raise ConfigError("\n".join(lines)) from None
