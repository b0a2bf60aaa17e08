"""NanoBench flight CSV (Crazyflie 2.1 under Vicon; shared/data/real/README.md) as a Recording.

Columns and what we checked on the published flights (B2, B5, B6):
- `t` Unix time (Vicon host clock), a 100 Hz grid; `px py pz` m and `qx qy qz qw` (scalar last,
  body-to-world) from Vicon.  The Vicon `roll pitch yaw` columns equal the ZYX Euler angles of
  the quaternion within 5e-7 rad, so they are radians (the dataset says degrees).
- `imu_acc_*` in g (acc_z about 1.00 at rest); `imu_gyro_*` in rad/s, not the firmware's deg/s:
  against the body rate of the Vicon quaternion their ratio is 0.15 to 0.85 (deg/s would give
  about 57).  `read` checks that ratio on every file and refuses one it cannot place.
- `motor_motor_m1..m4`: firmware 2025.12 logs motor.mK as the duty at the motor (after battery
  compensation, motors.c motor_ratios).  On the grid they are not integers: the dataset
  interpolated every stream onto the grid (motors at about 85 Hz, battery at about 8 Hz, by the
  `_metadata.yaml` row counts), so a held sample cannot be told from a fresh one.
- `att_stateEstimate_*` the onboard EKF in degrees, pitch inverted (legacy CF2 convention).
The Vicon frame (z up) is taken as W; its x axis is the arena's, not North.
"""
from __future__ import annotations

import io
import math
import zlib
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from sim.readers.common import (G0_M_S2, Notes, Reader, ReaderError, Vehicle, build, euler_from_rotation,
                                n_rotors, rotation_from_quaternion, rotor_log_names)

FORMAT = "nanobench_csv"
VEHICLE = "crazyflie21.yaml"        # what flies these logs (configs/vehicle/): taken, and said, without --vehicle
WHAT = "a NanoBench log (a Crazyflie 2.1)"
_SIGNATURE = ("t", "px", "py", "pz", "qx", "qy", "qz", "qw")
# ratio of the logged gyro to the Vicon body rate (both in rad/s if the gyro is): well inside
# [0.05, 5] when the log is rad/s, near 57 when it is deg/s
_RAD_S_RATIO = (0.05, 5.0)
_DEG_S_RATIO = (15.0, 200.0)


def detect_header(names: list[str]) -> bool:
    return all(n in names for n in _SIGNATURE) and any(n.startswith(("motor_motor_", "imu_")) for n in names)


MAX_TEXT_BYTES = 1 << 30


def _read_table(path: Path, raw: bytes, notes: Notes) -> tuple[list[str], np.ndarray]:
    if raw[:2] == b"\x1f\x8b":
        d = zlib.decompressobj(16 + zlib.MAX_WBITS)
        try:
            data = d.decompress(raw, MAX_TEXT_BYTES)
        except zlib.error as e:
            raise ReaderError(f"{path}: a gzip file that cannot be decompressed: {e}") from None
        if d.unconsumed_tail:
            raise ReaderError(f"{path}: decompresses to more than {MAX_TEXT_BYTES} bytes")
        if not d.eof:
            notes.add("the gzip stream is cut short: the rows before the cut are read")
        raw = data
    text = raw.decode("utf-8")
    lines = text.splitlines()
    if not lines:
        raise ReaderError(f"{path}: empty file")
    names = [n.strip() for n in lines[0].split(",")]
    if not detect_header(names):
        raise ReaderError(f"{path}: not a NanoBench CSV (needs columns {', '.join(_SIGNATURE)})")
    body = [ln for ln in lines[1:] if ln.strip()]
    # a torn last line (copy cut short) is dropped, as sim.recording does
    if body and body[-1].count(",") != len(names) - 1:
        body.pop()
    try:
        rows = np.genfromtxt(io.StringIO("\n".join(body)), delimiter=",", dtype=float,
                             invalid_raise=True, ndmin=2) if body else np.zeros((0, len(names)))
    except ValueError as e:
        raise ReaderError(f"{path}: {str(e).splitlines()[-1].strip()}") from None
    if rows.shape[1] != len(names):
        raise ReaderError(f"{path}: rows have {rows.shape[1]} fields, the header {len(names)}")
    return names, rows


def _metadata(path: Path) -> dict:
    stem = path.name.removesuffix(".gz").removesuffix(".csv")
    side = path.with_name(stem + "_metadata.yaml")
    if not side.is_file():
        return {}
    import yaml
    try:
        data = yaml.safe_load(side.read_text())
    except (OSError, yaml.YAMLError):
        return {}
    return data if isinstance(data, dict) else {}


def _body_rate_from_quaternion(t, w, x, y, z) -> np.ndarray:
    """Body angular rate [n, 3] rad/s of the attitude quaternion: omega_B = 2 conj(q) dq/dt."""
    q = np.column_stack([w, x, y, z])
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    d = np.gradient(q, t, axis=0)
    w, x, y, z = q.T
    dw, dx, dy, dz = d.T
    return 2 * np.column_stack([w * dx - x * dw - y * dz + z * dy,
                                w * dy + x * dz - y * dw - z * dx,
                                w * dz - x * dy + y * dx - z * dw])


def read(path: Path, vehicle: Vehicle | None = None):
    raw = path.read_bytes()
    notes = Notes()
    try:
        names, rows = _read_table(path, raw, notes)
    except (OSError, UnicodeDecodeError) as e:
        raise ReaderError(f"{path}: cannot read: {e}") from None
    if len(rows) < 3:
        raise ReaderError(f"{path}: only {len(rows)} rows")
    c = {n: rows[:, i] for i, n in enumerate(names)}
    t_abs = c["t"]
    cols: dict[str, np.ndarray] = {"t": t_abs - t_abs[0]}
    used = set(_SIGNATURE) | {"roll", "pitch", "yaw"}

    motor_cols = [n for n in names if n.startswith("motor_motor_")]
    if motor_cols:
        for i, ln in enumerate(rotor_log_names(vehicle, path, "this NanoBench log"), start=1):
            col = f"motor_motor_{ln}"
            if col not in c:
                raise ReaderError(f"{vehicle.label}: rotors.{i - 1}.log_name '{ln}': no column {col} in this "
                                  f"log (it has {', '.join(motor_cols)})")
            cols[f"pwm{i}"] = c[col]
            used.add(col)
        notes.add("pwm columns are motor.mK of firmware 2025.12: the duty at the motor, after battery compensation")
    else:
        notes.add("no motor commands in this log: pwm columns are blank")

    for a in "xyz":
        cols[f"mocap_{a}"] = c[f"p{a}"]
    notes.add("position and attitude from Vicon motion capture; the Vicon frame (z up) taken as W")
    r = rotation_from_quaternion(c["qw"], c["qx"], c["qy"], c["qz"])
    cols["mocap_roll"], cols["mocap_pitch"], cols["mocap_yaw"] = euler_from_rotation(r)

    gyro = [f"imu_gyro_{a}" for a in "xyz"]
    if all(g in c for g in gyro):
        g = np.column_stack([c[k] for k in gyro])
        w = _body_rate_from_quaternion(cols["t"], c["qw"], c["qx"], c["qy"], c["qz"])
        ok = np.all(np.isfinite(g), axis=1) & np.all(np.isfinite(w), axis=1)
        ratio = float(np.sqrt(np.sum(g[ok] ** 2) / max(np.sum(w[ok] ** 2), 1e-30))) if ok.any() else math.nan
        if _RAD_S_RATIO[0] <= ratio <= _RAD_S_RATIO[1]:
            scale, unit = 1.0, "rad/s"
        elif _DEG_S_RATIO[0] <= ratio <= _DEG_S_RATIO[1]:
            scale, unit = math.pi / 180.0, "deg/s"
        else:
            raise ReaderError(f"{path}: imu_gyro: cannot tell its unit (rms ratio to the Vicon body rate "
                              f"{ratio:.3g}, neither about 1 for rad/s nor about 57 for deg/s)")
        for k, a in enumerate("xyz"):
            cols[f"gyro_{a}"] = g[:, k] * scale
        used.update(gyro)
        notes.add(f"imu_gyro read as {unit} (rms ratio {ratio:.2f} to the Vicon quaternion's body rate)")
    else:
        notes.add("no gyro in this log")
    if all(f"imu_acc_{a}" in c for a in "xyz"):
        for a in "xyz":
            cols[f"acc_{a}"] = c[f"imu_acc_{a}"] * G0_M_S2
            used.add(f"imu_acc_{a}")
    else:
        notes.add("no accelerometer in this log")
    if "pwr_pm_vbat" in c:
        cols["battery_v"] = c["pwr_pm_vbat"]
        used.add("pwr_pm_vbat")
    else:
        notes.add("no battery voltage in this log")

    for a in "xyz":
        for src, dst in ((f"v{a}", f"vicon_v{a}"), (f"w{a}_vicon", f"vicon_w{a}"),
                         (f"est_stateEstimate_{a}", f"est_{a}"), (f"est_stateEstimate_v{a}", f"est_v{a}")):
            if src in c:
                cols[dst] = c[src]
                used.add(src)
        if f"est_stateEstimate_a{a}" in c:
            cols[f"est_a{a}"] = c[f"est_stateEstimate_a{a}"] * G0_M_S2
            used.add(f"est_stateEstimate_a{a}")
    for ang, sign in (("roll", 1.0), ("pitch", -1.0), ("yaw", 1.0)):
        src = f"att_stateEstimate_{ang}"
        if src in c:
            cols[f"est_{ang}"] = sign * np.radians(c[src])
            used.add(src)
    if "att_stateEstimate_pitch" in c:
        notes.add("est_roll/pitch/yaw: the onboard EKF in rad, its pitch negated to nose-down positive")
    rest = [n for n in names if n not in used]
    for n in rest:
        cols["log_" + n] = c[n]
    if rest:
        notes.add(f"{len(rest)} other columns kept as log_<name> in the dataset's units")

    md = _metadata(path)
    dur = float(t_abs[-1] - t_abs[0])
    rc = md.get("row_counts") if isinstance(md.get("row_counts"), dict) else {}
    if rc:
        rates = ", ".join(f"{k} {float(v) / dur:.0f} Hz" for k, v in rc.items() if isinstance(v, (int, float)))
        notes.add(f"streams interpolated onto the {len(t_abs) / dur:.0f} Hz grid by the dataset "
                  f"(no held or fresh samples to tell apart); source rates: {rates}")
    else:
        notes.add("streams interpolated onto the grid by the dataset; no _metadata.yaml beside it for their rates")
    meta = {"clock": "Unix time (Vicon host)", "start_time_unix_s": f"{t_abs[0]:.6f}",
            "start_time_utc": datetime.fromtimestamp(float(t_abs[0]), timezone.utc).isoformat(),
            "rate_hz": f"{(len(t_abs) - 1) / dur:.2f}"}
    for k in ("crazyflie_id", "firmware_version", "trajectory_id", "battery_voltage_start", "battery_voltage_end"):
        if k in md:
            meta[k] = md[k]
    return build(path, FORMAT, cols, n_rotors(vehicle), notes, meta, vehicle)


READER = Reader(FORMAT, WHAT, read, lambda head: detect_header(head.names), suffixes=(".csv", ".csv.gz"),
                priority=60, vehicle=VEHICLE, signature="header t, px.., qx.., motor_motor_.. or imu_..")
