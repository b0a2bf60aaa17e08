"""The lab's Optitrack stream (`configs/natnet/*.yaml`): ports, the rigid body, and Motive's frame in W.

Motive streams positions and orientations in its own frame, Y up by default,
with the horizontal axes wherever the ground plane was calibrated.  The lab's
file says, per W axis, which signed Motive axis it is (`w_from_optitrack`), and
where Motive's origin lies in W.  The rigid body is created in Motive with the
vehicle level and facing W x (North), so its zero orientation is the vehicle's
zero attitude; then with C the matrix of `w_from_optitrack`:

    p_W = C p_O + origin_in_w_m,        R_WB = C R_O(q) C^T

(R_O(q) the rigid body's rotation in Motive's frame, its local axes those of
Motive when created; R_WB body-to-W, Euler angles as model.md).  The emulator
applies the inverse to serve a W pose as Motive would.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from pydantic import Field, field_validator

from sim.config import CONFIG_DIR, _Strict, load
from sim.rotation import euler_from_rotmat, quat_from_euler, quat_from_rotmat, rotmat_from_quat

NATNET_DIR = CONFIG_DIR / "natnet"
DEFAULT_NATNET = NATNET_DIR / "default.yaml"
_AXES = {"x": 0, "y": 1, "z": 2}


class StreamSettings(_Strict):
    command_port: int = Field(1510, ge=0, le=65535, description="Motive's command port (connect, model definitions)")
    data_port: int = Field(1511, ge=1, le=65535, description="multicast frames arrive here")
    multicast: bool = Field(False, description="frames to the multicast group (Motive 'Multicast'), else unicast "
                                               "to each connected client")
    multicast_group: str = "239.255.42.99"
    interface: str | None = Field(None, description="local address the client binds its sockets to and joins "
                                                    "the multicast group on; null: the local address that "
                                                    "routes to Motive (never every interface unless 0.0.0.0 is "
                                                    "written here)")
    keepalive_s: float = Field(1.0, gt=0, le=10, description="a unicast client re-sends connect/keep-alive this often")
    natnet_version: list[int] = Field([4, 1, 0, 0], min_length=4, max_length=4,
                                      description="version the client asks for (the server's answer decides)")

    @field_validator("multicast_group")
    @classmethod
    def _group(cls, v):
        parts = v.split(".")
        if len(parts) != 4 or not all(p.isdigit() and 0 <= int(p) <= 255 for p in parts) or not 224 <= int(parts[0]) <= 239:
            raise ValueError(f"'{v}' is not an IPv4 multicast address (224.0.0.0 .. 239.255.255.255)")
        return v


class PlausibilitySettings(_Strict):
    """What a frame of the vehicle's rigid body must satisfy to be flown on (backend/natnet/gate.py).

    Times are the vehicle's seconds; positions W, m."""

    acquire_frames: int = Field(10, ge=2, le=1000, description="consecutive mutually consistent frames before "
                                                               "the pose is trusted (at start and after a reset)")
    max_speed_m_s: float = Field(3.0, gt=0, le=50, description="fastest the vehicle can move: a frame implying "
                                                               "more is refused ('velocity')")
    max_step_m: float = Field(0.05, gt=0, le=5, description="a frame further than this (plus max_speed_m_s x the "
                                                            "time since the last trusted one) from it is refused "
                                                            "('jump')")
    max_yaw_rate_rad_s: float = Field(6.0, gt=0, le=100, description="fastest heading change")
    max_yaw_step_rad: float = Field(0.2, gt=0, le=3.2, description="heading step allowed beyond max_yaw_rate_rad_s "
                                                                   "x the time since the last trusted frame")
    prediction_tolerance_m: float = Field(0.05, gt=0, le=5, description="a frame further than this from the "
                                          "vehicle's prediction (last trusted pose, velocity, the acceleration its "
                                          "attitude commands) is refused ('prediction')")
    accel_uncertainty_m_s2: float = Field(4.0, ge=0, le=100, description="how wrong that acceleration may be: the "
                                          "prediction's tolerance grows by half this x the time since the last "
                                          "trusted frame squared")
    velocity_time_constant_s: float = Field(0.05, gt=0, le=5, description="the trusted track's velocity is "
                                            "smoothed over about this long")
    divergence_window_s: float = Field(0.25, gt=0, le=5, description="frames keep arriving but none is plausible "
                                       "for this long: the pose has diverged from the prediction, a failsafe "
                                       "(the station stops trusting the Optitrack and the vehicle lands)")
    stamp_lead_max_s: float = Field(0.05, gt=0, le=1, description="the gate times frames by Motive's stamps "
                                    "(a burst of frames keeps its frame period) only while they run at most this "
                                    "far ahead of the arrivals; else by arrival, so stamps that leap ahead cannot "
                                    "widen its allowances")
    report_hold_s: float = Field(2.0, gt=0, le=600, description="/health warns this long (wall s) after a frame "
                                 "was refused or a datagram came from another sender than Motive")
    divergence_refused_fraction: float = Field(0.3, gt=0, le=1, description="more than this share of the frames "
                                               "within the window refused: diverged (two streams for one body)")
    imu_velocity_tolerance_m_s: float = Field(0.5, gt=0, le=10, description="the trusted track's horizontal "
                                              "velocity may change this much more, over the window, than the "
                                              "attitude's accelerations integrate to; more: diverged (the IMU "
                                              "disagrees)")
    bounds_margin_m: float = Field(0.5, ge=0, le=50, description="a pose further than this outside the lab's "
                                                                 "bounds (server settings view.lab_bounds_m) is "
                                                                 "refused ('outside')")


class FrameSettings(_Strict):
    w_from_optitrack: list[str] = Field(min_length=3, max_length=3,
                                        description="W x, y, z as signed Motive axes, e.g. ['-z', '-x', '+y']")
    origin_in_w_m: list[float] = Field([0.0, 0.0, 0.0], min_length=3, max_length=3,
                                       description="where Motive's origin is in W, m")

    @field_validator("w_from_optitrack")
    @classmethod
    def _rotation(cls, v):
        for a in v:
            if len(a) != 2 or a[0] not in "+-" or a[1] not in _AXES:
                raise ValueError(f"axis '{a}' must be a sign and an axis: +x, -x, +y, -y, +z or -z")
        if sorted(a[1] for a in v) != ["x", "y", "z"]:
            raise ValueError(f"{v} must name each of Motive's axes x, y, z once")
        if round(np.linalg.det(_matrix(v))) != 1:
            raise ValueError(f"{v} is a reflection (left-handed), not a rotation: flip the sign of one axis")
        return v

    @property
    def matrix(self) -> np.ndarray:
        return _matrix(self.w_from_optitrack)


class EmulatorSettings(_Strict):
    """What `qball emulate --natnet-out` serves (its Optitrack model: rate, latency and noise are the vehicle's
    sensor config, `mocap:`, so the emulator's tracker is the simulator's)."""

    server_name: str = "qball emulate"
    rigid_body_name: str = Field("Qball", min_length=1)
    rigid_body_id: int = Field(1, ge=0)
    natnet_version: list[int] = Field([4, 1, 0, 0], min_length=4, max_length=4)
    clock_hz: int = Field(10_000_000, gt=0, description="ticks per second of the frames' clock stamps")
    client_timeout_s: float = Field(5.0, gt=0, description="a unicast client silent this long stops receiving")


class NatNetConfig(_Strict):
    name: str
    description: str = ""
    stream: StreamSettings = StreamSettings()
    rigid_body: int | str = Field(1, description="the vehicle's trackable: its streaming id, or its name in Motive")
    stale_s: float = Field(0.05, gt=0, le=1.0, description="a pose older than this goes up the link as 'not "
                                                            "tracked' (the vehicle holds it meanwhile)")
    frame: FrameSettings
    plausibility: PlausibilitySettings = PlausibilitySettings()
    emulator: EmulatorSettings = EmulatorSettings()

    @field_validator("rigid_body")
    @classmethod
    def _body(cls, v):
        if isinstance(v, str) and not v.strip():
            raise ValueError("rigid body name is empty")
        if isinstance(v, int) and v < 0:
            raise ValueError(f"rigid body id {v} is negative")
        return v


def load_natnet_config(path: str | Path | None = None) -> NatNetConfig:
    return load(NatNetConfig, Path(path) if path is not None else DEFAULT_NATNET)


def parse_address(text: str, default_port: int | None, option: str) -> tuple[str, int]:
    """(host, port) of 'HOST[:PORT]'; ValueError naming the option when it is not one."""
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = text, ""
    if not host or (port == "" and default_port is None) or (port and not port.isdigit()) \
            or (port and not 0 <= int(port) <= 65535):
        need = "HOST:PORT" if default_port is None else "HOST[:PORT]"
        raise ValueError(f"{option} '{text}': expected {need}, e.g. 127.0.0.1:1510")
    return host, int(port) if port else default_port


def _matrix(axes) -> np.ndarray:
    C = np.zeros((3, 3))
    for row, a in enumerate(axes):
        C[row, _AXES[a[1]]] = 1.0 if a[0] == "+" else -1.0
    return C


class FrameConversion:
    """Motive pose <-> W pose for one lab (see the module docstring)."""

    def __init__(self, frame: FrameSettings):
        self.C = frame.matrix
        self.origin = np.array(frame.origin_in_w_m, float)

    def to_w(self, position, quaternion_xyzw) -> tuple[np.ndarray, tuple[float, float, float]]:
        """(position in W (m), (roll, pitch, yaw) rad) of a Motive position and quaternion (qx, qy, qz, qw)."""
        qx, qy, qz, qw = quaternion_xyzw
        n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        if not n > 0:
            raise ValueError("zero quaternion")
        R = self.C @ rotmat_from_quat(qw / n, qx / n, qy / n, qz / n) @ self.C.T
        return self.C @ np.asarray(position, float) + self.origin, euler_from_rotmat(R)

    def from_w(self, position_w, euler) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
        """Inverse of to_w: (Motive position, quaternion (qx, qy, qz, qw)) of a W position and Euler angles."""
        p = self.C.T @ (np.asarray(position_w, float) - self.origin)
        w, x, y, z = quat_from_euler(*euler)
        R = self.C.T @ rotmat_from_quat(w, x, y, z) @ self.C
        qw, qx, qy, qz = (float(v) for v in quat_from_rotmat(R))
        return (float(p[0]), float(p[1]), float(p[2])), (qx, qy, qz, qw)

