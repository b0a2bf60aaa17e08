"""Camera poses as numpy arrays, built from a camera file or from yaw/pitch.

Camera frame C (pinhole convention): x right in the image, y down in the image,
z forward along the optical axis.  A camera's pose is its position c in W (m)
and R = R_world_from_camera, whose columns are C's axes expressed in W; a world
point p is at q = R^T (p - c) in C.

Field of view: a point is inside when q_z > 0 and |q_x| <= tan(hfov/2) q_z and
|q_y| <= tan(vfov/2) q_z, i.e. its image falls on the sensor rectangle.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sim.dop.config import CameraEntry, CameraFileConfig, SensorConfig

_UP = np.array([0.0, 0.0, 1.0])


def rotation_from_yaw_pitch_roll(yaw_rad, pitch_rad, roll_rad=0.0) -> np.ndarray:
    """R_world_from_camera for an optical axis at azimuth yaw (from +x toward +y) and elevation pitch.

    With roll 0 the image rows are level: the camera's x (right) axis is
    horizontal, so a camera looking straight down (pitch = -90 deg) still has a
    defined image orientation, set by yaw.  Broadcasts over array inputs,
    returning (..., 3, 3).
    """
    yaw, pitch, roll = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (yaw_rad, pitch_rad, roll_rad)))
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    fwd = np.stack([cp * cy, cp * sy, sp], axis=-1)
    right0 = np.stack([sy, -cy, np.zeros_like(yaw)], axis=-1)  # fwd x up, normalised; horizontal
    down0 = np.cross(fwd, right0)
    cr, sr = np.cos(roll)[..., None], np.sin(roll)[..., None]
    right = cr * right0 + sr * down0
    down = -sr * right0 + cr * down0
    return np.stack([right, down, fwd], axis=-1)


def yaw_pitch_towards(position, target) -> tuple[np.ndarray, np.ndarray]:
    """Yaw and pitch (rad) of the direction from position to target; broadcasts over leading axes."""
    d = np.asarray(target, dtype=float) - np.asarray(position, dtype=float)
    yaw = np.arctan2(d[..., 1], d[..., 0])
    pitch = np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1]))
    return yaw, pitch


def pan(rotation: np.ndarray, angle_rad: float) -> np.ndarray:
    """Turn a camera about its own image-vertical (y, down) axis; positive turns toward the image's right."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    right, down, fwd = rotation[:, 0], rotation[:, 1], rotation[:, 2]
    return np.stack([c * right - s * fwd, down, c * fwd + s * right], axis=-1)


def tilt(rotation: np.ndarray, angle_rad: float) -> np.ndarray:
    """Turn a camera about its own image-horizontal (x, right) axis; positive raises the optical axis."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    right, down, fwd = rotation[:, 0], rotation[:, 1], rotation[:, 2]
    return np.stack([right, c * down + s * fwd, c * fwd - s * down], axis=-1)


def _entry_rotation(entry: CameraEntry, default_aim) -> np.ndarray:
    if entry.rotation_world_from_camera is not None:
        r = np.array(entry.rotation_world_from_camera, dtype=float)
    elif entry.orientation_deg is not None:
        o = entry.orientation_deg
        r = rotation_from_yaw_pitch_roll(math.radians(o.yaw), math.radians(o.pitch), math.radians(o.roll))
    else:
        aim = entry.aim_point_m if entry.aim_point_m is not None else default_aim
        yaw, pitch = yaw_pitch_towards(entry.position_m, aim)
        r = rotation_from_yaw_pitch_roll(yaw, pitch)
    if entry.pan_offset_deg:
        r = pan(r, math.radians(entry.pan_offset_deg))
    if entry.tilt_offset_deg:
        r = tilt(r, math.radians(entry.tilt_offset_deg))
    return r


@dataclass(frozen=True)
class CameraArray:
    """N cameras as arrays (all in W, metres).

    positions (N,3); rotations (N,3,3) R_world_from_camera; tan_half_h/v (N,)
    tangents of the half field-of-view angles; sigma_rad (N,) bearing noise.
    """

    positions: np.ndarray
    rotations: np.ndarray
    tan_half_h: np.ndarray
    tan_half_v: np.ndarray
    sigma_rad: np.ndarray
    names: tuple[str, ...] = field(default=())

    def __post_init__(self):
        n = len(self.positions)
        if self.positions.shape != (n, 3) or self.rotations.shape != (n, 3, 3):
            raise ValueError("positions must be (N,3) and rotations (N,3,3)")
        for a in (self.tan_half_h, self.tan_half_v, self.sigma_rad):
            if a.shape != (n,):
                raise ValueError("per-camera arrays must be (N,)")
        if not self.names:
            object.__setattr__(self, "names", tuple(str(i + 1) for i in range(n)))

    def __len__(self) -> int:
        return len(self.positions)

    @property
    def forward(self) -> np.ndarray:
        """(N,3) unit optical axes in W."""
        return self.rotations[:, :, 2]

    @classmethod
    def from_poses(cls, positions, rotations, sensor: SensorConfig, names=()) -> "CameraArray":
        positions = np.asarray(positions, dtype=float).reshape(-1, 3)
        rotations = np.asarray(rotations, dtype=float).reshape(-1, 3, 3)
        n = len(positions)
        th = math.tan(math.radians(sensor.hfov_deg) / 2)
        tv = math.tan(math.radians(sensor.vfov_deg) / 2)
        return cls(positions, rotations, np.full(n, th), np.full(n, tv), np.full(n, sensor.sigma_rad), tuple(names))

    @classmethod
    def from_config(cls, cfg: CameraFileConfig) -> "CameraArray":
        pos = np.array([c.position_m for c in cfg.cameras], dtype=float)
        rot = np.stack([_entry_rotation(c, cfg.default_aim_point_m) for c in cfg.cameras])
        return cls.from_poses(pos, rot, cfg.sensor, [c.name for c in cfg.cameras])

    def concat(self, other: "CameraArray") -> "CameraArray":
        return CameraArray(
            np.concatenate([self.positions, other.positions]),
            np.concatenate([self.rotations, other.rotations]),
            np.concatenate([self.tan_half_h, other.tan_half_h]),
            np.concatenate([self.tan_half_v, other.tan_half_v]),
            np.concatenate([self.sigma_rad, other.sigma_rad]),
            self.names + other.names,
        )

    def transformed(self, rotation: np.ndarray, translation=(0.0, 0.0, 0.0)) -> "CameraArray":
        """The same rig moved rigidly: p -> rotation @ p + translation (used by invariance tests)."""
        rotation = np.asarray(rotation, dtype=float)
        pos = self.positions @ rotation.T + np.asarray(translation, dtype=float)
        rot = np.einsum("ij,njk->nik", rotation, self.rotations)
        return CameraArray(pos, rot, self.tan_half_h, self.tan_half_v, self.sigma_rad, self.names)


def camera_entries(cams: CameraArray) -> list[dict]:
    """Camera file entries (yaw/pitch/roll form) for a CameraArray, e.g. the optimizer's result."""
    out = []
    for name, p, r in zip(cams.names, cams.positions, cams.rotations):
        fwd, right = r[:, 2], r[:, 0]
        yaw = math.degrees(math.atan2(fwd[1], fwd[0]))
        pitch = math.degrees(math.asin(max(-1.0, min(1.0, fwd[2]))))
        level_right = rotation_from_yaw_pitch_roll(math.radians(yaw), math.radians(pitch))[:, 0]
        down0 = np.cross(fwd, level_right)
        roll = math.degrees(math.atan2(float(right @ down0), float(right @ level_right)))
        out.append({
            "name": str(name),
            "position_m": [round(float(v), 4) for v in p],
            "orientation_deg": {"yaw": round(yaw, 3), "pitch": round(pitch, 3), "roll": round(roll, 3)},
        })
    return out
