"""Crazyflie micro-SD deck logs (binary "usdlog", decoded by `usdlog_format`) as a Recording.

What the firmware's variables mean (bitcraze/crazyflie-firmware, the log groups' @brief docs):
- `motor.mK` is the mixer's request and `pwm.mK_pwm` the duty sent to the motor after battery
  compensation (firmware before Nov 2022, commit 96a23724; CrazyPAD has both, their ratio is about
  1.08 at 3.5 V).  The vehicle file's thrust map takes the duty at the motor, so `pwmN` is
  `pwm.mK_pwm` when the log has it; `motor.mK` then goes to `pwm_reqN`.
- `stateEstimate.x/y/z` m, `vx/vy/vz` m/s, `ax/ay/az` in g (world frame, `az` without gravity),
  `roll/pitch/yaw` degrees with the pitch inverted ("legacy CF2 body coordinate system",
  kalman_core.c stores -pitch): model.md's pitch (nose down positive) is -radians(stateEstimate.pitch)
  (legacy CF2 sign).  Roll (right side down) and yaw (nose left) keep their sign.
- `gyro.x/y/z` deg/s and `acc.x/y/z` g, body x forward, y left, z up.
- `controller.r_roll/r_pitch/r_yaw` are the gyro in rad/s with r_pitch = -gyro.y (controller_pid.c);
  `controller.accelz` is acc.z in g.
- `pm.vbatMV` mV, `pm.vbat` V.
The estimator's world frame (z up, x wherever the positioning system put it) is taken as W.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from sim.readers.common import (G0_M_S2, Notes, Reader, ReaderError, Vehicle, build, euler_from_rotation,
                                n_rotors, rotation_from_quaternion, rotor_log_names)
from sim.readers.usdlog_format import UsdlogError, decode_usdlog, looks_like_usdlog

FORMAT = "crazyflie_usdlog"
VEHICLE = "crazyflie21.yaml"        # what flies these logs (configs/vehicle/): taken, and said, without --vehicle
WHAT = "a Crazyflie micro-SD log"
MAX_BYTES = 1 << 30     # a micro-SD log of an hour at 1 kHz is far smaller; bigger is not a log


def detect(head: bytes) -> bool:
    return looks_like_usdlog(head)


def read(path: Path, vehicle: Vehicle | None = None):
    size = path.stat().st_size
    if size > MAX_BYTES:
        raise ReaderError(f"{path}: {size} bytes is too large for a Crazyflie micro-SD log")
    try:
        log = decode_usdlog(path.read_bytes())
    except UsdlogError as e:
        raise ReaderError(f"{path}: {e}") from None
    notes = Notes()
    if not log.crc_ok:
        notes.add(f"no valid CRC at the end: the log was cut; decoded {log.records} whole records "
                  f"({log.trailing_bytes} bytes after the last one dropped)")
    used = [e for e in log.events.values() if len(e.timestamps_s) and e.variables]
    if not used:
        raise ReaderError(f"{path}: no records with logged variables")
    # the periodic event carries the flight; other events (trigger-driven) are sparse
    ev = max(used, key=lambda e: len(e.timestamps_s))
    for other in log.events.values():
        if other is not ev:
            notes.add(f"event '{other.name}' ({len(other.timestamps_s)} records) not converted")
    ts, v = ev.timestamps_s, dict(ev.values)
    keep = np.concatenate([[True], np.diff(ts) > 0])
    if not keep.all():
        notes.add(f"{int((~keep).sum())} records with a repeated or earlier timestamp dropped")
        ts = ts[keep]
        v = {k: a[keep] for k, a in v.items()}
    if len(ts) < 2:
        raise ReaderError(f"{path}: only {len(ts)} record(s) in event '{ev.name}'")
    cols: dict[str, np.ndarray] = {"t": ts - ts[0]}
    used_vars: set[str] = set()
    pwm_source = None     # which command the pwm columns hold: only like may be compared with like

    def take(name):
        used_vars.add(name)
        return v[name]

    # --- motors, by the vehicle file's log_name
    has_motors = any(k.startswith("motor.m") or k.startswith("pwm.m") for k in v)
    if has_motors:
        names = rotor_log_names(vehicle, path, "this Crazyflie log")
        at_motor = all(f"pwm.{n}_pwm" in v for n in names)
        requested = all(f"motor.{n}" in v for n in names)
        if not (at_motor or requested):
            missing = [n for n in names if f"pwm.{n}_pwm" not in v and f"motor.{n}" not in v]
            i = [r.log_name for r in vehicle.config.rotors].index(missing[0])
            raise ReaderError(f"{vehicle.label}: rotors.{i}.log_name '{missing[0]}': no motor.{missing[0]} or "
                              f"pwm.{missing[0]}_pwm in this log (it has "
                              f"{', '.join(k for k in v if k.startswith(('motor.', 'pwm.')))})")
        for i, n in enumerate(names, start=1):
            if at_motor:
                cols[f"pwm{i}"] = take(f"pwm.{n}_pwm")
                if requested:
                    cols[f"pwm_req{i}"] = take(f"motor.{n}")
            else:
                cols[f"pwm{i}"] = take(f"motor.{n}")
        pwm_source = "duty at the motor (pwm.mK_pwm)" if at_motor else "mixer request (motor.mK)"
        if at_motor:
            notes.add("pwm columns are pwm.mK_pwm, the duty at the motor after battery compensation"
                      + ("; motor.mK (the mixer's request, before it) in pwm_req columns" if requested else ""))
        else:
            notes.add("motor commands before battery compensation (motor.mK; no pwm.mK_pwm in this log)")
    elif vehicle is not None and vehicle.config.log_mixer is not None and all(
            k in v for k in vehicle.config.log_mixer.inputs):
        lm = vehicle.config.log_mixer
        c = np.column_stack([v[k] for k in lm.inputs]).astype(float)   # kept as log_ columns too
        u = np.clip(c @ np.asarray(lm.rotors, float).T, 0.0, vehicle.config.pwm_max)
        for i in range(u.shape[1]):
            cols[f"pwm{i + 1}"] = u[:, i]
        pwm_source = "mixer request (motor.mK)"
        notes.add(f"no motor commands in this log: pwm columns rebuilt from {', '.join(lm.inputs)} with the "
                  f"firmware's mixer in the vehicle file ({lm.source or 'log_mixer'}), before battery compensation")
    else:
        notes.add("no motor commands in this log: pwm columns are blank")

    # --- IMU
    if all(f"gyro.{a}" in v for a in "xyz"):
        for a in "xyz":
            cols[f"gyro_{a}"] = np.radians(take(f"gyro.{a}"))
    elif all(f"controller.r_{a}" in v for a in ("roll", "pitch", "yaw")):
        cols["gyro_x"] = take("controller.r_roll")
        cols["gyro_y"] = -take("controller.r_pitch")
        cols["gyro_z"] = take("controller.r_yaw")
        notes.add("gyro from controller.r_roll/r_pitch/r_yaw (rad/s, r_pitch = -gyro.y)")
    if all(f"acc.{a}" in v for a in "xyz"):
        for a in "xyz":
            cols[f"acc_{a}"] = take(f"acc.{a}") * G0_M_S2
    elif "controller.accelz" in v:
        cols["acc_z"] = take("controller.accelz") * G0_M_S2
        notes.add("accelerometer: only acc_z (controller.accelz); acc_x and acc_y are absent")
    if "gyro_x" not in cols and "acc_z" not in cols:
        notes.add("no raw IMU: gyro and accelerometer columns are absent")
    elif "gyro_x" not in cols:
        notes.add("no gyro in this log")

    # --- onboard estimate in the place of motion capture
    se = "stateEstimate."
    if all(f"{se}{a}" in v for a in "xyz"):
        for a in "xyz":
            cols[f"mocap_{a}"] = take(f"{se}{a}")
        notes.add("position (and attitude) from the onboard estimator (stateEstimate: the IMU fused with the "
                  "deck's positioning, e.g. Lighthouse), not motion capture; its world frame (z up) taken as W")
    else:
        notes.add("no position in this log: mocap columns are absent")
    for a in "xyz":
        if f"{se}v{a}" in v:
            cols[f"est_v{a}"] = take(f"{se}v{a}")
        if f"{se}a{a}" in v:
            cols[f"est_a{a}"] = take(f"{se}a{a}") * G0_M_S2
    if f"{se}az" in v:
        notes.add("est_ax/ay/az: the estimator's acceleration in W, m/s^2, gravity removed")
    if all(f"{se}q{a}" in v for a in "wxyz"):
        r = rotation_from_quaternion(*(take(f"{se}q{a}") for a in "wxyz"))
        cols["mocap_roll"], cols["mocap_pitch"], cols["mocap_yaw"] = euler_from_rotation(r)
    else:
        if f"{se}roll" in v:
            cols["mocap_roll"] = np.radians(take(f"{se}roll"))
        if f"{se}pitch" in v:
            cols["mocap_pitch"] = -np.radians(take(f"{se}pitch"))
            notes.add("mocap_pitch = -stateEstimate.pitch (the firmware logs pitch inverted, nose up positive)")
        if f"{se}yaw" in v:
            cols["mocap_yaw"] = np.radians(take(f"{se}yaw"))
    lacking = [ang for ang in ("roll", "pitch", "yaw") if f"mocap_{ang}" not in cols]
    if len(lacking) == 3:
        notes.add("no attitude in this log: mocap_roll/pitch/yaw are absent")
    for ang in lacking if len(lacking) < 3 else []:
        notes.add(f"no {ang} in this log")

    # --- battery
    if "pm.vbatMV" in v:
        cols["battery_v"] = take("pm.vbatMV") / 1000.0
    elif "pm.vbat" in v:
        cols["battery_v"] = take("pm.vbat")
    else:
        notes.add("no battery voltage in this log")

    rest = [k for k in v if k not in used_vars]
    for k in rest:
        cols["log_" + k.replace(".", "_")] = v[k]
    if rest:
        notes.add(f"{len(rest)} other log variables kept as log_<group>_<name> in firmware units")
    rate = (len(ts) - 1) / (ts[-1] - ts[0])
    notes.add(f"one stream ('{ev.name}' event): {len(ts)} records at {rate:.1f} Hz on the Crazyflie clock")
    meta = {"clock": "Crazyflie boot clock (the file holds no absolute time)",
            **({"pwm_source": pwm_source} if pwm_source else {}),
            "start_time_s": f"{ts[0]:.6f}", "rate_hz": f"{rate:.2f}", "usdlog_version": log.version,
            "crc_ok": log.crc_ok}
    return build(path, FORMAT, cols, n_rotors(vehicle), notes, meta, vehicle)


READER = Reader(FORMAT, WHAT, read, lambda head: detect(head.raw), suffixes=(), priority=20, vehicle=VEHICLE,
                signature="usdlog header")
