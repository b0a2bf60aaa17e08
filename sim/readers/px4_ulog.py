"""PX4 flight logs (ULog, read with pyulog) as a Recording.

PX4's frames are fixed by its firmware: body FRD (x forward, y right, z down), local position NED.
Ours are body FLU and W = x North, y West, z Up, so with T = diag(1, -1, -1):
  position W = T p_NED; body vectors B = T v_FRD; attitude R_W<-B = T R_NED<-FRD T.
Topics used: actuator_motors (control[k], normalised 0..1, PX4 motor k+1) or actuator_outputs
(output[k], the output's unit, PWM us on a PWM ESC), chosen per rotor by the vehicle file's
`log_name` ("motorN" or "outputN"); sensor_combined (gyro_rad, accelerometer_m_s2);
vehicle_local_position (x, y, z); vehicle_attitude (q, scalar first); battery_status (voltage_v).
The time grid is the motor topic's samples (the diagnosis' input); every other stream is held
on it, with a `<stream>_fresh` 0/1 column marking the rows where a new sample arrived.
"""
from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import numpy as np

from sim.readers.common import (Notes, Reader, ReaderError, Vehicle, build, euler_from_rotation, hold_on_grid,
                                n_rotors, rotation_from_quaternion, rotor_log_names, stream_rate_hz)

FORMAT = "px4_ulog"
VEHICLE = None           # any vehicle: the one --vehicle names
MAGIC = b"ULog\x01\x12\x35"
_TOPICS = ["actuator_motors", "actuator_outputs", "sensor_combined", "vehicle_local_position",
           "vehicle_attitude", "battery_status"]
_T = np.diag([1.0, -1.0, -1.0])


def detect(head: bytes) -> bool:
    return head[:7] == MAGIC


def _topic(ulog, name):
    """The first instance (multi_id 0) of a topic, or None."""
    found = [d for d in ulog.data_list if d.name == name]
    found.sort(key=lambda d: d.multi_id)
    return found[0] if found else None


def _motor_source(name: str) -> tuple[str, str]:
    m = re.fullmatch(r"(motor|output)(\d+)", name)
    if not m or int(m[2]) < 1:
        raise ValueError(name)
    k = int(m[2]) - 1
    return ("actuator_motors", f"control[{k}]") if m[1] == "motor" else ("actuator_outputs", f"output[{k}]")


def read(path: Path, vehicle: Vehicle | None = None):
    try:
        from pyulog import ULog
    except ImportError:
        raise ReaderError(f"{path}: PX4 ULog needs pyulog, which this installation lacks") from None
    try:
        # pyulog prints its warnings; they would break the one-line contract of the command
        with contextlib.redirect_stdout(io.StringIO()):
            ulog = ULog(str(path), _TOPICS)
    except Exception as e:  # noqa: BLE001 - pyulog raises several types for a bad file
        raise ReaderError(f"{path}: not a readable ULog file: {str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
    notes = Notes()
    if ulog.file_corruption:
        notes.add("pyulog found corrupt bytes in the file and skipped to the next sync marker")
    names = rotor_log_names(vehicle, path, "this PX4 log")
    sources = []
    for i, ln in enumerate(names):
        try:
            sources.append(_motor_source(ln))
        except ValueError:
            raise ReaderError(f"{vehicle.label}: rotors.{i}.log_name '{ln}': a PX4 log names a motor 'motorN' "
                              f"(actuator_motors) or 'outputN' (actuator_outputs), N from 1") from None
    topics = {s[0] for s in sources}
    if len(topics) > 1:
        raise ReaderError(f"{vehicle.label}: rotors.*.log_name mix actuator_motors and actuator_outputs")
    mtopic = topics.pop()
    mot = _topic(ulog, mtopic)
    if mot is None:
        raise ReaderError(f"{path}: no {mtopic} topic in this log (the vehicle file's log_name needs it)")
    t_us = mot.data["timestamp"].astype(np.int64)
    keep = np.concatenate([[True], np.diff(t_us) > 0])
    t_us = t_us[keep]
    if len(t_us) < 2:
        raise ReaderError(f"{path}: only {len(t_us)} {mtopic} samples")
    t0 = int(t_us[0])
    t = (t_us - t0) * 1e-6
    cols: dict[str, np.ndarray] = {"t": t}
    for i, (_, field) in enumerate(sources, start=1):
        if field not in mot.data:
            raise ReaderError(f"{vehicle.label}: rotors.{i - 1}.log_name '{names[i - 1]}': no {mtopic}.{field} "
                              f"in this log")
        cols[f"pwm{i}"] = mot.data[field][keep].astype(float)
    notes.add(f"pwm columns from {mtopic} ({'normalised 0..1' if mtopic == 'actuator_motors' else 'output units'}) "
              f"at {stream_rate_hz(t):.0f} Hz, the time grid")

    def held(topic, fields, label):
        d = _topic(ulog, topic)
        if d is None or any(f not in d.data for f in fields):
            return None
        ts = (d.data["timestamp"].astype(np.int64) - t0) * 1e-6
        order = np.argsort(ts, kind="stable")
        ts = ts[order]
        out = []
        fresh = None
        for f in fields:
            v, fresh = hold_on_grid(t, ts, d.data[f][order].astype(float))
            out.append(v)
        cols[f"{label}_fresh"] = fresh
        notes.add(f"{label}: {topic} at {stream_rate_hz(ts):.0f} Hz held on the grid ({label}_fresh marks new samples)")
        return out

    imu = held("sensor_combined", [f"gyro_rad[{k}]" for k in range(3)] + [f"accelerometer_m_s2[{k}]" for k in range(3)],
               "imu")
    if imu is None:
        notes.add("no raw IMU: gyro and accelerometer columns are absent")
    else:
        g = _T @ np.vstack(imu[:3])
        a = _T @ np.vstack(imu[3:])
        for k, ax in enumerate("xyz"):
            cols[f"gyro_{ax}"], cols[f"acc_{ax}"] = g[k], a[k]
    pos = held("vehicle_local_position", ["x", "y", "z"], "position")
    if pos is None:
        notes.add("no vehicle_local_position: mocap_x/y/z are absent")
    else:
        p = _T @ np.vstack(pos)
        for k, ax in enumerate("xyz"):
            cols[f"mocap_{ax}"] = p[k]
        notes.add("position is PX4's local position estimate (NED, turned to W), not raw motion capture")
    att = held("vehicle_attitude", [f"q[{k}]" for k in range(4)], "attitude")
    if att is None:
        notes.add("no vehicle_attitude: attitude columns are absent")
    else:
        r = rotation_from_quaternion(*att)
        cols["mocap_roll"], cols["mocap_pitch"], cols["mocap_yaw"] = euler_from_rotation(_T @ r @ _T)
    bat = held("battery_status", ["voltage_v"], "battery")
    if bat is None:
        notes.add("no battery voltage in this log")
    else:
        cols["battery_v"] = bat[0]
    meta = {"clock": "PX4 boot clock", "start_time_s": f"{t0 * 1e-6:.6f}",
            "log_start_time_s": f"{ulog.start_timestamp * 1e-6:.6f}", "rate_hz": f"{stream_rate_hz(t):.2f}"}
    return build(path, FORMAT, cols, n_rotors(vehicle), notes, meta, vehicle)


READER = Reader(FORMAT, "a PX4 ULog", read, lambda head: detect(head.raw), suffixes=(".ulg",), priority=10,
                vehicle=VEHICLE, signature="ULog magic")
