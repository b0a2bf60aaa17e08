"""Waypoint management state machine (gnc.md, Fig. 16-17), with landing, abort and failsafes.

States 0-4 are the thesis': Initialize, Take off, Go to waypoint, Hover at
waypoint, Continuous hover.  Around them what an operator needs: 5 Landing
(throttle down, a land command, the mission's end, or a failsafe: Optitrack
lost or link timeout), 6 Landed (motors stopped), 7 Aborted (motors off at
once).  Precedence each tick: abort, then landing triggers, then the normal
transitions.

Waypoints are rows (x m, y m, height m, heading rad, wait s) in W.  Deviation
from the thesis: take-off holds the horizontal position the vehicle had when it
left state 0 (the thesis commands x = z = 0; the same when it starts at the
origin, which its flights did).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit
from pydantic import Field, model_validator

from sim.config import CONFIG_DIR, _Strict, load
from sim.layout import Layout
from sim.rotation import wrap_angle



@dataclass
class Waypoint:
    """One waypoint in W: position (m), heading (rad, positive turns the nose left), wait after arrival (s)."""

    x_m: float
    y_m: float
    height_m: float
    heading_rad: float = 0.0
    wait_s: float = 0.0


ST_INIT, ST_TAKEOFF, ST_GOTO, ST_HOVER, ST_CONT_HOVER, ST_LANDING, ST_LANDED, ST_ABORTED = range(8)
STATE_NAMES = ["initialize", "take_off", "go_to_waypoint", "hover_at_waypoint",
               "continuous_hover", "landing", "landed", "aborted"]

# land reasons (flag_land is set for any of them)
LAND_NONE, LAND_THROTTLE, LAND_COMMAND, LAND_MISSION_END, LAND_MOCAP_LOST, LAND_LINK_TIMEOUT = range(6)
LAND_REASONS = ["", "throttle_down", "land_command", "mission_end", "mocap_lost", "link_timeout"]


class FsmConfig(_Strict):
    init_time_s: float = Field(ge=0)
    throttle_threshold: float = Field(gt=0, lt=1)
    takeoff_tolerance_m: float = Field(gt=0)
    takeoff_hold_s: float = Field(ge=0)
    position_tolerance_m: float = Field(gt=0)
    mocap_timeout_s: float = Field(gt=0)
    landed_height_m: float = Field(ge=0)
    landed_hold_s: float = Field(ge=0)
    x_limits_m: list[float] = Field(min_length=2, max_length=2)
    y_limits_m: list[float] = Field(min_length=2, max_length=2)
    height_limits_m: list[float] = Field(min_length=2, max_length=2)
    heading_limit_deg: float = Field(gt=0, le=180)
    command_rate_limit_m_s: float = Field(gt=0)
    heading_rate_limit_deg_s: float = Field(gt=0)

    @model_validator(mode="after")
    def _ordered(self):
        for name in ("x_limits_m", "y_limits_m", "height_limits_m"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{name}: lower limit {lo} must be below upper limit {hi}")
        return self


def load_fsm_config(path: str | Path | None = None) -> FsmConfig:
    return load(FsmConfig, path or CONFIG_DIR / "guidance" / "waypoint_fsm.yaml")


# parameter array fp
FSM_PARAMS = Layout("fsm_params", [
    ("fp_init_t", "s"), ("fp_thr", "throttle threshold"), ("fp_to_tol", "m"), ("fp_to_hold", "s"),
    ("fp_pos_tol", "m"), ("fp_mocap_to", "s"), ("fp_landed_h", "m"), ("fp_landed_hold", "s"),
    ("fp_xmin", "m"), ("fp_xmax", "m"), ("fp_ymin", "m"), ("fp_ymax", "m"), ("fp_hmin", "m"), ("fp_hmax", "m"),
    ("fp_hdg_max", "rad"), ("fp_rate", "m/s"), ("fp_land_at_end", "0/1"), ("fp_hdg_rate", "rad/s"),
])
FSM_PARAMS.export(globals(), size_name="NFP")

# memory array fm
FSM_MEMORY = Layout("fsm_memory", [
    ("fm_state", "ST_*"), ("fm_wp", "waypoint index"), ("fm_t", "time since start, s"),
    ("fm_t_state", "time in the state, s"), ("fm_t_cond", "time a transition condition has held, s"),
    ("fm_hold_x", "m"), ("fm_hold_y", "m"), ("fm_hold_yaw", "rad"), ("fm_thr_up", "0/1"),
    ("fm_land_reason", "LAND_*"), ("fm_cmd_x", "rate-limited command, m"), ("fm_cmd_y", "m"), ("fm_cmd_init", "0/1"),
    ("fm_cmd_yaw", "rad"),
])
FSM_MEMORY.export(globals(), size_name="NFM")

# inputs from the operator / link
INPUTS = Layout("inputs", [
    ("in_throttle", "stick, 0..1"), ("in_land", "0/1"), ("in_abort", "0/1"), ("in_link_timeout", "0/1"),
    ("in_guidance", "0 waypoints, 1 trajectory reference"),
    ("in_ref", 10, "trajectory reference: x, y, z, vx, vy, vz, ax, ay, az, yaw (W; m, m/s, m/s^2, rad)"),
    ("in_mocap_ext", "1: the motion-capture sample is in_mocap (sent up the link), not the vehicle's own tracker"),
    ("in_mocap", 7, "that sample: x, y, z, roll, pitch, yaw (W; m, rad), valid 0/1"),
])
INPUTS.export(globals(), size_name="NIN")
INPUT_SLOTS = {"throttle": IN_THROTTLE, "land": IN_LAND, "abort": IN_ABORT,           # noqa: F821 (generated)
               "link_timeout": IN_LINK_TIMEOUT, "guidance": IN_GUIDANCE}             # noqa: F821

# outputs fo
FSM_OUTPUTS = Layout("fsm_outputs", [
    ("fo_cmd_x", "m"), ("fo_cmd_y", "m"), ("fo_cmd_h", "m"), ("fo_cmd_yaw", "rad"), ("fo_motors", "0/1"),
    ("fo_phase", "0 flight, 1 take-off, 2 landing"), ("fo_pos_ctrl", "0/1"),
    ("fo_vx_ff", "m/s"), ("fo_vy_ff", "m/s"), ("fo_ax_ff", "m/s^2"), ("fo_ay_ff", "m/s^2"), ("fo_az_ff", "m/s^2"),
])
FSM_OUTPUTS.export(globals(), size_name="NFO")


def write_reference(inp: np.ndarray, pos, vel, acc, yaw: float) -> None:
    """Put a trajectory reference (W frame; m, m/s, m/s^2, rad) into the input slots IN_REF..IN_REF+9."""
    inp[IN_REF:IN_REF + 3] = pos
    inp[IN_REF + 3:IN_REF + 6] = vel
    inp[IN_REF + 6:IN_REF + 9] = acc
    inp[IN_REF + 9] = yaw


def fsm_params(cfg: FsmConfig, land_at_end: bool = False) -> np.ndarray:
    fp = np.zeros(NFP)
    fp[FP_INIT_T], fp[FP_THR] = cfg.init_time_s, cfg.throttle_threshold
    fp[FP_TO_TOL], fp[FP_TO_HOLD], fp[FP_POS_TOL] = cfg.takeoff_tolerance_m, cfg.takeoff_hold_s, cfg.position_tolerance_m
    fp[FP_MOCAP_TO], fp[FP_LANDED_H], fp[FP_LANDED_HOLD] = cfg.mocap_timeout_s, cfg.landed_height_m, cfg.landed_hold_s
    fp[FP_XMIN], fp[FP_XMAX] = cfg.x_limits_m
    fp[FP_YMIN], fp[FP_YMAX] = cfg.y_limits_m
    fp[FP_HMIN], fp[FP_HMAX] = cfg.height_limits_m
    fp[FP_HDG_MAX] = math.radians(cfg.heading_limit_deg)
    fp[FP_RATE] = cfg.command_rate_limit_m_s
    fp[FP_LAND_AT_END] = 1.0 if land_at_end else 0.0
    fp[FP_HDG_RATE] = math.radians(cfg.heading_rate_limit_deg_s)
    return fp


# inline: called with each state as a constant, each call would otherwise compile a function of its own
# (numba types a constant argument as Literal[int](value) and compiles the callee for it: 7 for _enter)
@njit(cache=True, error_model="numpy", inline="always")
def _enter(fm, state):
    fm[FM_STATE] = state
    fm[FM_T_STATE] = 0.0
    fm[FM_T_COND] = 0.0


@njit(cache=True, error_model="numpy", inline="always")
def _start_landing(fm, reason, pos_x, pos_y, yaw):
    """Land where the vehicle is, keeping its heading, and remember why."""
    fm[FM_LAND_REASON] = reason
    fm[FM_HOLD_X] = pos_x
    fm[FM_HOLD_Y] = pos_y
    fm[FM_HOLD_YAW] = yaw
    _enter(fm, ST_LANDING)


@njit(cache=True, error_model="numpy")
def _clip(v, lo, hi):
    return min(max(v, lo), hi)


@njit(cache=True, error_model="numpy")
def fsm_step(fm, fp, wps, inp, pos_x, pos_y, height, yaw, mocap_age, dt, out):
    """One 200 Hz tick of the state machine: update fm, write commands into out (FO_* layout)."""
    fm[FM_T] += dt
    fm[FM_T_STATE] += dt
    st = int(fm[FM_STATE])
    n_wp = wps.shape[0]
    wp = int(fm[FM_WP])
    airborne = st == ST_TAKEOFF or st == ST_GOTO or st == ST_HOVER or st == ST_CONT_HOVER
    if inp[IN_THROTTLE] > fp[FP_THR]:
        fm[FM_THR_UP] = 1.0

    # 1. abort: motors off now, whatever the state
    if inp[IN_ABORT] > 0.5 and st != ST_ABORTED:
        _enter(fm, ST_ABORTED)
        st = ST_ABORTED
    # 2. landing triggers, in order of precedence
    elif airborne:
        reason = LAND_NONE
        if inp[IN_LINK_TIMEOUT] > 0.5:
            reason = LAND_LINK_TIMEOUT
        elif mocap_age > fp[FP_MOCAP_TO]:
            reason = LAND_MOCAP_LOST
        elif inp[IN_LAND] > 0.5:
            reason = LAND_COMMAND
        elif fm[FM_THR_UP] > 0.5 and inp[IN_THROTTLE] < fp[FP_THR]:
            reason = LAND_THROTTLE
        if reason != LAND_NONE:
            _start_landing(fm, reason, pos_x, pos_y, yaw)
            st = ST_LANDING
            airborne = False

    # 3. normal transitions
    if st == ST_INIT:
        fm[FM_HOLD_X] = pos_x
        fm[FM_HOLD_Y] = pos_y
        fm[FM_HOLD_YAW] = yaw
        if fm[FM_T] > fp[FP_INIT_T] and inp[IN_THROTTLE] > fp[FP_THR] and n_wp > 0:
            fm[FM_WP] = 0.0
            wp = 0
            _enter(fm, ST_TAKEOFF)
            st = ST_TAKEOFF
    elif st == ST_TAKEOFF:
        if abs(height - wps[wp, 2]) < fp[FP_TO_TOL]:
            fm[FM_T_COND] += dt
        else:
            fm[FM_T_COND] = 0.0
        if fm[FM_T_COND] >= fp[FP_TO_HOLD]:
            _enter(fm, ST_GOTO)
            st = ST_GOTO
    elif st == ST_GOTO:
        if inp[IN_GUIDANCE] < 0.5:
            err = math.sqrt((wps[wp, 0] - pos_x) ** 2 + (wps[wp, 1] - pos_y) ** 2 + (wps[wp, 2] - height) ** 2)
            if err < fp[FP_POS_TOL]:
                _enter(fm, ST_HOVER)
                st = ST_HOVER
    elif st == ST_HOVER:
        if fm[FM_T_STATE] > wps[wp, 4]:
            if wp < n_wp - 1:
                wp += 1
                fm[FM_WP] = wp
                _enter(fm, ST_GOTO)
                st = ST_GOTO
            else:
                _enter(fm, ST_CONT_HOVER)
                st = ST_CONT_HOVER
    elif st == ST_CONT_HOVER:
        if fp[FP_LAND_AT_END] > 0.5 and inp[IN_GUIDANCE] < 0.5:
            _start_landing(fm, LAND_MISSION_END, pos_x, pos_y, yaw)
            st = ST_LANDING
    elif st == ST_LANDING:
        if height <= fp[FP_LANDED_H]:
            fm[FM_T_COND] += dt
        else:
            fm[FM_T_COND] = 0.0
        if fm[FM_T_COND] >= fp[FP_LANDED_HOLD]:
            _enter(fm, ST_LANDED)
            st = ST_LANDED

    # 4. commands of the state
    for i in range(NFO):
        out[i] = 0.0
    out[FO_POS_CTRL] = 1.0
    out[FO_PHASE] = 0.0
    if st == ST_INIT or st == ST_LANDED or st == ST_ABORTED:
        cx, cy, ch, cyaw = fm[FM_HOLD_X], fm[FM_HOLD_Y], 0.0, yaw
        out[FO_MOTORS] = 0.0
        out[FO_POS_CTRL] = 0.0
    elif st == ST_TAKEOFF:
        cx, cy, ch, cyaw = fm[FM_HOLD_X], fm[FM_HOLD_Y], wps[wp, 2], fm[FM_HOLD_YAW]
        out[FO_MOTORS] = 1.0
        out[FO_PHASE] = 1.0
    elif st == ST_LANDING:
        cx, cy, ch, cyaw = fm[FM_HOLD_X], fm[FM_HOLD_Y], 0.0, fm[FM_HOLD_YAW]
        out[FO_MOTORS] = 1.0
        out[FO_PHASE] = 2.0
        if mocap_age > fp[FP_MOCAP_TO]:
            out[FO_POS_CTRL] = 0.0   # no position: descend level
    elif inp[IN_GUIDANCE] > 0.5:
        cx, cy, ch, cyaw = inp[IN_REF], inp[IN_REF + 1], inp[IN_REF + 2], inp[IN_REF + 9]
        out[FO_VX_FF] = inp[IN_REF + 3]
        out[FO_VY_FF] = inp[IN_REF + 4]
        out[FO_AX_FF] = inp[IN_REF + 6]
        out[FO_AY_FF] = inp[IN_REF + 7]
        out[FO_AZ_FF] = inp[IN_REF + 8]
        out[FO_MOTORS] = 1.0
    else:
        cx, cy, ch, cyaw = wps[wp, 0], wps[wp, 1], wps[wp, 2], wps[wp, 3]
        out[FO_MOTORS] = 1.0

    # command limits and the rate limiter on the position commands
    cx = _clip(cx, fp[FP_XMIN], fp[FP_XMAX])
    cy = _clip(cy, fp[FP_YMIN], fp[FP_YMAX])
    ch = _clip(ch, fp[FP_HMIN], fp[FP_HMAX])
    cyaw = _clip(cyaw, -fp[FP_HDG_MAX], fp[FP_HDG_MAX])
    if fm[FM_CMD_INIT] == 0.0:
        fm[FM_CMD_X] = cx
        fm[FM_CMD_Y] = cy
        fm[FM_CMD_YAW] = cyaw
        fm[FM_CMD_INIT] = 1.0
    step = fp[FP_RATE] * dt
    fm[FM_CMD_X] += _clip(cx - fm[FM_CMD_X], -step, step)
    fm[FM_CMD_Y] += _clip(cy - fm[FM_CMD_Y], -step, step)
    out[FO_CMD_X] = fm[FM_CMD_X]
    out[FO_CMD_Y] = fm[FM_CMD_Y]
    out[FO_CMD_H] = ch
    # heading slews at a bounded rate: a 120 deg step would spin the vehicle past the gyro's
    # +-75 deg/s range, where the yaw damper goes blind and the turn overshoots
    dyaw = wrap_angle(cyaw - fm[FM_CMD_YAW])
    ystep = fp[FP_HDG_RATE] * dt
    fm[FM_CMD_YAW] = wrap_angle(fm[FM_CMD_YAW] + _clip(dyaw, -ystep, ystep))
    out[FO_CMD_YAW] = fm[FM_CMD_YAW]
