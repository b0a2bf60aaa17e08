"""Link configuration (`configs/link/*.yaml`): message layouts of both directions, byte order, timing.

A QuaRC stream carries fixed-size messages of float64 with no header (link.md),
so the two ends agree on the layouts out of band: this file is that agreement.
A layout is an ordered list of named fields, each with plausibility limits; a
received message with a value outside its field's limits (or NaN where NaN is
not a legal "missing" marker) is rejected whole and never flown on.

Names follow the recording columns (recording.md) where a field is one, so
telemetry maps onto a recording by name; other names are carried through and
recorded as they are.  Units are those of the recording: SI, radians, W frame
(x North, y West, z Up).

Gains over the link: a command field may carry one onboard gain (`gain:
position.kp`, a path of the gains config, sim/control/gains.py); a layout with
such fields also carries `gains_version` both ways: the station counts up on
each change, the vehicle applies the carried values when the number changes
and reports the version in force, so a change is confirmed only when the
vehicle flies it.  A layout without them leaves the gains onboard (read-only
at the station).  A file may `extends: OTHER.yaml` and `append` fields to each
direction, so a variant of a layout is written once.

`check_vehicle` checks a link config against a vehicle config (the rotors and
sensors the fields name exist, their limits admit the vehicle's full range, the
telemetry rate is the vehicle's control rate), so a mismatch fails at load,
not in flight.
"""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field, field_validator, model_validator

from sim.config import CONFIG_DIR, ConfigError, SimConfig, _Strict, read_yaml, validate
from sim.control.gains import GainsConfig
from sim.flight import LOG_ROW, log_columns

LINK_DIR = CONFIG_DIR / "link"
DEFAULT_LINK = LINK_DIR / "default.yaml"
BYTES_PER_VALUE = 8   # float64, QuaRC's "double"

# The contract of this design (backend/link/vehicle.py): the ground station runs the waypoint
# state machine, so it must send commands and throttle, and receive what the machine reads.
STATION_TX_REQUIRED = ("throttle_stick", "cmd_x", "cmd_y", "cmd_z", "cmd_yaw")
# ... and every rotor's motor command, pwm1..pwmN of the vehicle it flies (check_vehicle: N from its file)
STATION_RX_REQUIRED = ("mocap_x", "mocap_y", "mocap_yaw", "sonar")
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
GAINS_VERSION = "gains_version"


def _gain_leaves(model=GainsConfig, prefix: str = "") -> dict[str, object]:
    """Every numeric leaf of the gains config: dotted path -> its pydantic field."""
    out = {}
    for name, f in model.model_fields.items():
        ann = f.annotation
        if isinstance(ann, type) and issubclass(ann, _Strict):
            out.update(_gain_leaves(ann, f"{prefix}{name}."))
        elif ann in (float, int):
            out[prefix + name] = f
    return out


GAIN_PATHS = _gain_leaves()


class FieldSpec(_Strict):
    """One float64 of a message: its name and what values are plausible."""

    name: str
    min: float | None = Field(None, description="smallest plausible value (unit of the field)")
    max: float | None = Field(None, description="largest plausible value")
    nan_ok: bool = Field(False, description="NaN means 'missing' here (e.g. Optitrack lost), not an error")
    unit: str = ""
    gain: str | None = Field(None, description="the onboard gain this command field carries (gains config path, "
                                               "e.g. position.kp)")

    @field_validator("name")
    @classmethod
    def _identifier(cls, v):
        if not _NAME.match(v):
            raise ValueError(f"field name '{v}' must be an identifier (letters, digits, _)")
        return v

    @field_validator("gain")
    @classmethod
    def _gain_path(cls, v):
        if v is not None and v not in GAIN_PATHS:
            raise ValueError(f"gain '{v}' is not a numeric gain (e.g. {', '.join(list(GAIN_PATHS)[:4])}, ...)")
        return v

    @model_validator(mode="after")
    def _ordered(self):
        if self.min is not None and self.max is not None and not self.min < self.max:
            raise ValueError(f"field '{self.name}': min {self.min} must be below max {self.max}")
        return self


class MessageLayout(_Strict):
    """The ordered fields of one direction, the sender's nominal rate and the declared size."""

    rate_hz: float = Field(gt=0, description="messages per second the sender sends")
    message_bytes: int | None = Field(None, gt=0, description="size the other end's model expects; checked "
                                                             "against 8 x number of fields")
    fields: list[FieldSpec] = Field(min_length=1)

    @model_validator(mode="after")
    def _unique_and_sized(self):
        seen = set()
        for f in self.fields:
            if f.name in seen:
                raise ValueError(f"field '{f.name}' appears twice")
            seen.add(f.name)
        n = len(self.fields)
        if self.message_bytes is not None and self.message_bytes != BYTES_PER_VALUE * n:
            raise ValueError(f"layout mismatch: message_bytes is {self.message_bytes} but {n} float64 fields "
                             f"make {BYTES_PER_VALUE * n} bytes")
        return self

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.fields]

    @property
    def size(self) -> int:
        return BYTES_PER_VALUE * len(self.fields)

    def field(self, name: str) -> FieldSpec | None:
        return next((f for f in self.fields if f.name == name), None)


class LinkTiming(_Strict):
    """Every time, rate and count the link machinery uses (seconds of wall time at rate factor 1)."""

    watchdog_s: float = Field(gt=0, description="no valid message for this long -> link lost (failsafe: land)")
    connect_timeout_s: float = Field(gt=0, description="a TCP connect still pending after this fails")
    backoff_initial_s: float = Field(gt=0, description="first wait before reconnecting")
    backoff_factor: float = Field(ge=1, description="wait grows by this factor after each failure")
    backoff_max_s: float = Field(gt=0, description="wait never exceeds this")
    peer_idle_timeout_s: float = Field(gt=0, description="a connected peer silent this long is dropped (frees "
                                                         "the server for a new client; the client reconnects)")
    poll_interval_s: float = Field(gt=0, le=0.1, description="longest sleep of the I/O thread")
    tx_buffer_messages: int = Field(ge=1, description="outgoing messages buffered while the socket is full; "
                                                      "more are dropped and counted")
    mismatch_window: int = Field(ge=2, description="recent messages (and quiet points) judged for a layout mismatch")
    mismatch_min_messages: int = Field(ge=1, description="judge only after this many on a connection")
    mismatch_fraction: float = Field(gt=0, le=1, description="rejected (or misaligned) share that means "
                                                             "'layout mismatch'")
    residue_check: bool = Field(True, description="also flag a mismatch when the stream keeps pausing "
                                                  "with part of a message pending")
    loop_max_lag_s: float = Field(gt=0, description="a paced loop further behind than this skips ahead "
                                                    "instead of bursting to catch up")
    gains_ack_timeout_s: float = Field(2.0, gt=0, le=30, description="a gain change the vehicle has not reported "
                                                                      "in force after this is an error")
    pose_hold_s: float = Field(0.05, gt=0, le=1.0, description="onboard: the Optitrack pose of the last command "
                                                                "is held this long, then counts as not tracked")
    tx_max_age_s: float = Field(0.05, gt=0, le=1.0, description="the station sends a command for at most this "
                                "long after its loop set it (a stalled loop, or a command it could not encode, "
                                "goes silent: the vehicle's watchdog lands it); land and abort are kept sent")
    mismatch_min_bad_fields: float = Field(3.0, ge=1, le=1000, description="rejected messages implausible in at "
                                           "least this many fields on average mean 'misaligned'; fewer is a "
                                           "glitch of one or two sensors, and only the messages it touched are "
                                           "rejected")
    mismatch_clear_messages: int = Field(5, ge=1, le=1000, description="a mismatch judged on implausible values "
                                         "clears after this many plausible messages in a row (a glitch of a few "
                                         "sensors costs only the messages it touched, and these); one judged on "
                                         "the stream's alignment needs a full mismatch_window")
    command_refusal_hold_s: float = Field(1.0, gt=0, le=60, description="health stays red this long after the "
                                          "station last had to refuse or replace a command")

    @model_validator(mode="after")
    def _order(self):
        if self.backoff_max_s < self.backoff_initial_s:
            raise ValueError("backoff_max_s must be at least backoff_initial_s")
        if self.mismatch_min_messages > self.mismatch_window:
            raise ValueError("mismatch_min_messages must not exceed mismatch_window")
        return self


class LinkConfig(_Strict):
    """Both directions of one vehicle's stream, as the ground station and the onboard model agree."""

    name: str
    description: str = ""
    byte_order: Literal["little", "big"] = "little"
    host_uri: str = Field("tcpip://localhost:18005", description="the host's stream server (appendix A)")
    host_to_qball: MessageLayout
    qball_to_host: MessageLayout
    timing: LinkTiming

    @model_validator(mode="after")
    def _station_contract(self):
        for direction, names in (("host_to_qball", STATION_TX_REQUIRED), ("qball_to_host", STATION_RX_REQUIRED)):
            have = set(getattr(self, direction).names)
            missing = [n for n in names if n not in have]
            if missing:
                raise ValueError(f"{direction}: missing field(s) {', '.join(missing)}, which the ground station's "
                                 f"state machine needs")
        if any(f.gain for f in self.qball_to_host.fields):
            raise ValueError("qball_to_host: gains travel up (host_to_qball); the vehicle reports gains_version")
        carried = [f.gain for f in self.host_to_qball.fields if f.gain]
        if len(set(carried)) != len(carried):
            raise ValueError(f"host_to_qball: a gain is carried twice ({', '.join(carried)})")
        if carried:
            for direction in ("host_to_qball", "qball_to_host"):
                if GAINS_VERSION not in getattr(self, direction).names:
                    raise ValueError(f"{direction}: fields carry gains, so '{GAINS_VERSION}' is needed both ways "
                                     f"(a change is confirmed when the vehicle reports it)")
        return self

    @property
    def gain_fields(self) -> dict[str, str]:
        """Command field name -> the gain path it carries (empty: the gains stay onboard)."""
        return {f.name: f.gain for f in self.host_to_qball.fields if f.gain}

    def with_byte_order(self, order: str) -> "LinkConfig":
        return self.model_copy(update={"byte_order": order})


def load_link_config(path: str | Path | None = None) -> LinkConfig:
    """Load a link config (default `configs/link/default.yaml`, the thesis' setup); ConfigError if bad."""
    path = Path(path) if path is not None else DEFAULT_LINK
    return validate(LinkConfig, _read_layout(path, ()), path)


def _read_layout(path: Path, seen: tuple) -> dict:
    """The file's mapping with `extends: BASE.yaml` resolved: the base, the file's keys over it, and each
    direction's `append: [fields]` after the base's fields (message_bytes and rate as the file says)."""
    data = read_yaml(path)
    base_name = data.pop("extends", None)
    if base_name is None:
        return data
    base_path = (path.parent / str(base_name)).resolve()
    if base_path in seen or base_path == path.resolve():
        raise ConfigError(f"{path}: extends '{base_name}' in a cycle")
    base = _read_layout(base_path, seen + (path.resolve(),))
    for key, value in data.items():
        if key in ("host_to_qball", "qball_to_host") and isinstance(value, dict) and isinstance(base.get(key), dict):
            merged = {**base[key], **{k: v for k, v in value.items() if k != "append"}}
            extra = value.get("append", [])
            if not isinstance(extra, list):
                raise ConfigError(f"{path}: field '{key}.append': a list of fields")
            merged["fields"] = list(base[key].get("fields", [])) + extra
            base[key] = merged
        else:
            base[key] = value
    return base


# --------------------------------------------------------------------------- codec
class Codec:
    """Encode/decode/check one direction's messages: fixed size, no framing, the configured byte order."""

    def __init__(self, layout: MessageLayout, byte_order: str):
        self.layout = layout
        self.names = layout.names
        self.n = len(self.names)
        self.size = layout.size
        self.dtype = np.dtype("<f8" if byte_order == "little" else ">f8")
        self.index = {n: i for i, n in enumerate(self.names)}
        self.lo = np.array([-math.inf if f.min is None else f.min for f in layout.fields])
        self.hi = np.array([math.inf if f.max is None else f.max for f in layout.fields])
        self.nan_ok = np.array([f.nan_ok for f in layout.fields])

    def encode(self, values: np.ndarray) -> bytes:
        v = np.asarray(values, float)
        if v.shape != (self.n,):
            raise ValueError(f"message needs {self.n} values, got shape {v.shape}")
        return v.astype(self.dtype).tobytes()

    def decode(self, data, offset: int = 0) -> np.ndarray:
        return np.frombuffer(data, dtype=self.dtype, count=self.n, offset=offset).astype(float)

    def bad_mask(self, values: np.ndarray) -> np.ndarray:
        """True for each implausible field (NaN where not allowed, infinite, outside its limits)."""
        nan = np.isnan(values)
        return (nan & ~self.nan_ok) | np.isinf(values) | (values < self.lo) | (values > self.hi)

    def first_bad(self, values: np.ndarray) -> int:
        """Index of the first implausible field, or -1 when every field is plausible."""
        idx = np.flatnonzero(self.bad_mask(values))
        return int(idx[0]) if idx.size else -1

    def safe(self, values: np.ndarray, fallback: np.ndarray | None = None) -> np.ndarray:
        """values made encodable: each finite value clamped into its field's limits, and each value not allowed
        (NaN, infinite) replaced by fallback's (when plausible) or by 0 clamped into the limits."""
        v = np.clip(np.asarray(values, float).copy(), self.lo, self.hi)
        bad = self.bad_mask(v)
        if bad.any():
            fb = np.clip(np.zeros(self.n) if fallback is None else np.asarray(fallback, float), self.lo, self.hi)
            fb = np.where(self.bad_mask(fb), np.clip(0.0, self.lo, self.hi), fb)
            v[bad] = fb[bad]
        return v

    def describe_bad(self, values: np.ndarray, i: int) -> str:
        f, x = self.layout.fields[i], float(values[i])
        if math.isnan(x):
            return f"{f.name} = NaN, not allowed in this field"
        return f"{f.name} = {x!r} outside [{f.min}, {f.max}]"


# --------------------------------------------------------------------------- vehicle agreement
_SENSOR_PREFIXES = ("gyro_", "acc_", "mocap_")
# the sensor signals of the log row (sim.flight.LOG_ROW), and the tracker's valid flag the station sends up
_KNOWN_SENSOR_FIELDS = {n for n in LOG_ROW.places if n.startswith(_SENSOR_PREFIXES)} | {"mocap_valid"}


def _admits(spec: FieldSpec, lo: float, hi: float) -> bool:
    return (spec.min is None or spec.min <= lo) and (spec.max is None or spec.max >= hi)


def check_vehicle(cfg: LinkConfig, sim: SimConfig, source: str | Path = "<link config>") -> None:
    """Raise ConfigError when the link config and the vehicle config disagree (see module doc)."""
    problems = []
    v, s = sim.vehicle, sim.sensors
    n_rotors = v.n_rotors
    # a field named like a log row's rotor column (pwmK, true_vK: sim.flight.LOG_ROW) must be one of this vehicle's
    row = set(log_columns(n_rotors))
    rotor_field = re.compile(rf"(?:{'|'.join(LOG_ROW.rotor_slots())})(\d+)")
    motors = [f"pwm{k}" for k in range(1, n_rotors + 1)]
    missing = [n for n in motors if n not in cfg.qball_to_host.names]
    if missing:
        problems.append(f"field 'qball_to_host': missing {', '.join(missing)}: the station records the motor "
                        f"command of each of the vehicle's {n_rotors} rotors")
    for direction in ("host_to_qball", "qball_to_host"):
        layout: MessageLayout = getattr(cfg, direction)
        for f in layout.fields:
            where = f"{direction}.{f.name}"
            m = rotor_field.fullmatch(f.name)
            if m and f.name not in row:
                problems.append(f"field '{where}': the vehicle has rotors 1..{n_rotors}, no rotor {m.group(1)}")
            if f.name.startswith(_SENSOR_PREFIXES) and f.name not in _KNOWN_SENSOR_FIELDS:
                problems.append(f"field '{where}': no such sensor signal (known: {', '.join(sorted(_KNOWN_SENSOR_FIELDS))})")
            if f.name.startswith("pwm") and m and not _admits(f, v.pwm_min, v.pwm_max):
                problems.append(f"field '{where}': limits [{f.min}, {f.max}] reject the vehicle's PWM range "
                                f"[{v.pwm_min}, {v.pwm_max}]")
            if f.name.startswith("gyro_") and not _admits(f, -s.imu.gyro_range_rad_s, s.imu.gyro_range_rad_s):
                problems.append(f"field '{where}': limits [{f.min}, {f.max}] reject the gyro's range "
                                f"+-{s.imu.gyro_range_rad_s} rad/s")
            if f.name == "sonar" and not _admits(f, s.sonar.min_range_m, s.sonar.max_range_m):
                problems.append(f"field '{where}': limits [{f.min}, {f.max}] reject the sonar's range "
                                f"[{s.sonar.min_range_m}, {s.sonar.max_range_m}] m")
            if f.name == "battery_v" and not _admits(f, sim.battery.v_empty_v, sim.battery.v_full_v):
                problems.append(f"field '{where}': limits [{f.min}, {f.max}] reject the battery's range "
                                f"[{sim.battery.v_empty_v}, {sim.battery.v_full_v}] V")
    rate = 1.0 / sim.settings.dt_s
    if abs(cfg.qball_to_host.rate_hz - rate) > 1e-6 * rate:
        problems.append(f"field 'qball_to_host.rate_hz': {cfg.qball_to_host.rate_hz:g} Hz, but the vehicle runs at "
                        f"{rate:g} Hz (one telemetry message per control period)")
    if problems:
        raise ConfigError("\n".join(f"{source}: {p}" for p in problems))
