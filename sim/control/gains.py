"""Controller gains and limits: the typed config (`configs/gains/`) and the flat array the loop reads.

Gains are data.  The compiled loop reads them from one float64 array, so a
live change is a whole new array swapped in between two control ticks: it is
never seen half-applied, and a value rejected by validation never reaches it.
"""
from __future__ import annotations

from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field

from sim.config import CONFIG_DIR, VehicleConfig, _Strict, load
from sim.control.lqr import attitude_lqr_gain


class Limits(_Strict):
    climit: float = Field(gt=0, le=0.05, description="roll/pitch PWM increment limit, duty")
    vlimit: float = Field(gt=0, le=5.0, description="horizontal velocity limit, m/s")
    vlimith: float = Field(gt=0, le=5.0, description="height velocity limit, m/s")
    limit_height_rate: bool = False
    tlimit: float = Field(gt=0, le=0.8, description="roll/pitch command limit, rad")


class PositionGains(_Strict):
    kp: float = Field(ge=0, description="rad per m")
    ki: float = Field(ge=0, description="rad per m s")
    kd: float = Field(gt=0, description="rad per m/s")
    integrator_limit_rad: float = Field(ge=0)


class CascadeGains(_Strict):
    kpos: float = Field(gt=0, description="(m/s) per m")
    kv_p: float = Field(ge=0, description="rad per m/s")
    kv_i: float = Field(ge=0, description="rad per m")
    integrator_limit_rad: float = Field(ge=0)
    inner_kp: float = Field(ge=0, description="duty per rad")
    inner_ki: float = Field(ge=0, description="duty per rad s")
    inner_kd: float = Field(ge=0, description="duty per rad/s")
    inner_integrator_limit: float = Field(ge=0, description="duty")


class HeadingGains(_Strict):
    kp: float = Field(ge=0, description="duty per rad")
    kd: float = Field(ge=0, description="duty per rad/s")
    limit: float = Field(gt=0, le=0.05, description="duty")


class HeightGains(_Strict):
    kp: float = Field(ge=0, description="duty per m")
    ki: float = Field(ge=0, description="duty per m s")
    kd: float = Field(ge=0, description="duty per m/s")
    ki_takeoff: float = Field(ge=0)
    ki_landing: float = Field(ge=0)
    integrator_limit: float = Field(ge=0)
    sigmoid_time_s: float = Field(gt=0, le=30)
    hover_feedforward: bool = True


class LqrWeights(_Strict):
    q: list[float] = Field(min_length=4, max_length=4, description="diag Q for [angle, rate, actuator, integral]")
    r: float = Field(gt=0)

    def model_post_init(self, _ctx):
        for i, v in enumerate(self.q):
            if v < 0:
                raise ValueError(f"q[{i}] must be >= 0")


class EstimatorGains(_Strict):
    cf_time_constant_s: float = Field(gt=0)
    velocity_filter_rad_s: float = Field(gt=0)
    sonar_filter_rad_s: float = Field(gt=0)


class FollowerPidGains(_Strict):
    """Cichella-style follower (gnc.md eq. 73-74): a_cmd = a_ref + kp e + kd e_dot (+ ki int e), then flatness."""

    kp: float = Field(ge=0, description="(m/s^2) per m of position error")
    kd: float = Field(ge=0, description="(m/s^2) per m/s of velocity error")
    ki: float = Field(ge=0, description="(m/s^2) per m s of integrated position error")
    integrator_limit_m_s2: float = Field(ge=0, description="clamp of ki * integral, m/s^2")


class So3Gains(_Strict):
    """Geometric tracking controller on SO(3) (Lee, Leok, McClamroch 2010); W frame, body rates."""

    kx: float = Field(gt=0, description="N per m of position error")
    kv: float = Field(gt=0, description="N per m/s of velocity error")
    ki: float = Field(ge=0, description="N per m s of integrated position error (not in Lee 2010: trims model error)")
    integrator_limit_n: float = Field(ge=0, description="clamp of ki * integral, N per axis")
    kr: list[float] = Field(min_length=3, max_length=3, description="N m per rad of attitude error, body x, y, z")
    kw: list[float] = Field(min_length=3, max_length=3, description="N m per rad/s of rate error, body x, y, z")
    height_source: Literal["sonar", "optitrack"] = "sonar"
    motor_lead_rad_s: float = Field(ge=0, description="lead filter moving the motor lag pole to this bandwidth, "
                                                      "rad/s (0: off); must exceed the motor bandwidth")

    def model_post_init(self, _ctx):
        for name in ("kr", "kw"):
            for i, v in enumerate(getattr(self, name)):
                if not v > 0:
                    raise ValueError(f"{name}[{i}] must be > 0")


class ReplanSettings(_Strict):
    """The update switch of the IDVD architecture (thesis Fig. 62), run by the ground side (sim/planning/fly.py)."""

    enabled: bool = True
    threshold_m: float = Field(gt=0, description="re-plan when |measured - reference position| exceeds this, m")
    check_period_s: float = Field(gt=0, description="how often the discrepancy is tested, s")
    min_interval_s: float = Field(ge=0, description="no new re-plan sooner than this after the last one, s")
    max_replans: int = Field(ge=0, description="re-plans allowed per manoeuvre")


class TrajectoryGains(_Strict):
    """Guidance source 1 (a trajectory reference): which follower flies it, and its gains."""

    follower: Literal["pid", "so3"] = "pid"
    pid: FollowerPidGains
    so3: So3Gains
    replan: ReplanSettings


class GainsConfig(_Strict):
    controller: Literal["quanser", "pid"] = "quanser"
    limits: Limits
    position: PositionGains
    cascade: CascadeGains
    heading: HeadingGains
    height: HeightGains
    inner_lqr: LqrWeights
    estimator: EstimatorGains
    trajectory: TrajectoryGains


def load_gains(path: str | Path | None = None) -> GainsConfig:
    return load(GainsConfig, path or CONFIG_DIR / "gains" / "default.yaml")


# ----------------------------------------------------------------- the flat gains array
_NAMES = [
    "controller",                                   # 0 quanser, 1 pid
    "climit", "vlimit", "vlimith", "limit_height_rate", "tlimit",
    "pos_kp", "pos_ki", "pos_kd", "pos_ilim",
    "cas_kpos", "cas_kvp", "cas_kvi", "cas_ilim",
    "in_kp", "in_ki", "in_kd", "in_ilim",
    "hdg_kp", "hdg_kd", "hdg_lim",
    "h_kp", "h_ki", "h_kd", "h_ki_to", "h_ki_land", "h_ilim", "h_sig_t", "h_ff",
    "lqr_roll_k1", "lqr_roll_k2", "lqr_roll_k3", "lqr_roll_k4",
    "lqr_pitch_k1", "lqr_pitch_k2", "lqr_pitch_k3", "lqr_pitch_k4",
    "cf_tau", "vel_w", "son_w",
    "motor_w",                                      # actuator model bandwidth for the v estimate, rad/s
    # trajectory followers (guidance source 1)
    "follower",                                     # 0 pid (Cichella, eq. 73-74), 1 so3 (Lee 2010)
    "fol_kp", "fol_kd", "fol_ki", "fol_ilim",
    "so3_kx", "so3_kv", "so3_ki", "so3_ilim",
    "so3_kr_x", "so3_kr_y", "so3_kr_z", "so3_kw_x", "so3_kw_y", "so3_kw_z",
    "so3_height_src",                               # 0 sonar, 1 Optitrack
    "so3_lead_w",                                   # motor-lag lead filter bandwidth, rad/s (0 off)
    # the flight software's (nominal) vehicle model, from the vehicle config
    "veh_mass", "veh_jxx", "veh_jyy", "veh_jzz", "veh_k", "veh_kyaw", "veh_arm",
]
IDX = {n: i for i, n in enumerate(_NAMES)}
NG = len(_NAMES)
# module-level integer constants the compiled controllers read
(G_CONTROLLER, G_CLIMIT, G_VLIMIT, G_VLIMITH, G_LIMIT_H_RATE, G_TLIMIT,
 G_POS_KP, G_POS_KI, G_POS_KD, G_POS_ILIM,
 G_CAS_KPOS, G_CAS_KVP, G_CAS_KVI, G_CAS_ILIM,
 G_IN_KP, G_IN_KI, G_IN_KD, G_IN_ILIM,
 G_HDG_KP, G_HDG_KD, G_HDG_LIM,
 G_H_KP, G_H_KI, G_H_KD, G_H_KI_TO, G_H_KI_LAND, G_H_ILIM, G_H_SIG_T, G_H_FF,
 G_LQR_ROLL, _r2, _r3, _r4, G_LQR_PITCH, _p2, _p3, _p4,
 G_CF_TAU, G_VEL_W, G_SON_W, G_MOTOR_W,
 G_FOLLOWER, G_FOL_KP, G_FOL_KD, G_FOL_KI, G_FOL_ILIM,
 G_SO3_KX, G_SO3_KV, G_SO3_KI, G_SO3_ILIM,
 G_SO3_KR, _kr2, _kr3, G_SO3_KW, _kw2, _kw3,
 G_SO3_HEIGHT_SRC, G_SO3_LEAD_W,
 G_VEH_MASS, G_VEH_JXX, G_VEH_JYY, G_VEH_JZZ, G_VEH_K, G_VEH_KYAW, G_VEH_ARM) = range(NG)

FOLLOWER_PID, FOLLOWER_SO3 = 0.0, 1.0
HEIGHT_SONAR, HEIGHT_OPTITRACK = 0.0, 1.0


def pack_gains(g: GainsConfig, vehicle: VehicleConfig) -> np.ndarray:
    """The gains array for the compiled loop; the LQR inner loops are designed here from the vehicle."""
    a = np.zeros(NG)
    a[G_CONTROLLER] = 0.0 if g.controller == "quanser" else 1.0
    lim = g.limits
    a[G_CLIMIT], a[G_VLIMIT], a[G_VLIMITH], a[G_TLIMIT] = lim.climit, lim.vlimit, lim.vlimith, lim.tlimit
    a[G_LIMIT_H_RATE] = 1.0 if lim.limit_height_rate else 0.0
    p = g.position
    a[G_POS_KP], a[G_POS_KI], a[G_POS_KD], a[G_POS_ILIM] = p.kp, p.ki, p.kd, p.integrator_limit_rad
    c = g.cascade
    a[G_CAS_KPOS], a[G_CAS_KVP], a[G_CAS_KVI], a[G_CAS_ILIM] = c.kpos, c.kv_p, c.kv_i, c.integrator_limit_rad
    a[G_IN_KP], a[G_IN_KI], a[G_IN_KD], a[G_IN_ILIM] = c.inner_kp, c.inner_ki, c.inner_kd, c.inner_integrator_limit
    h = g.heading
    a[G_HDG_KP], a[G_HDG_KD], a[G_HDG_LIM] = h.kp, h.kd, h.limit
    z = g.height
    a[G_H_KP], a[G_H_KI], a[G_H_KD] = z.kp, z.ki, z.kd
    a[G_H_KI_TO], a[G_H_KI_LAND], a[G_H_ILIM], a[G_H_SIG_T] = z.ki_takeoff, z.ki_landing, z.integrator_limit, z.sigmoid_time_s
    a[G_H_FF] = vehicle.hover_duty_above_idle if z.hover_feedforward else 0.0
    q, r = g.inner_lqr.q, g.inner_lqr.r
    a[G_LQR_ROLL:G_LQR_ROLL + 4] = attitude_lqr_gain(vehicle, "roll", q, r)
    a[G_LQR_PITCH:G_LQR_PITCH + 4] = attitude_lqr_gain(vehicle, "pitch", q, r)
    e = g.estimator
    a[G_CF_TAU], a[G_VEL_W], a[G_SON_W] = e.cf_time_constant_s, e.velocity_filter_rad_s, e.sonar_filter_rad_s
    a[G_MOTOR_W] = sum(m.bandwidth_rad_s for m in vehicle.motors) / 4.0
    tr = g.trajectory
    a[G_FOLLOWER] = FOLLOWER_PID if tr.follower == "pid" else FOLLOWER_SO3
    f = tr.pid
    a[G_FOL_KP], a[G_FOL_KD], a[G_FOL_KI], a[G_FOL_ILIM] = f.kp, f.kd, f.ki, f.integrator_limit_m_s2
    s = tr.so3
    a[G_SO3_KX], a[G_SO3_KV], a[G_SO3_KI], a[G_SO3_ILIM] = s.kx, s.kv, s.ki, s.integrator_limit_n
    a[G_SO3_KR:G_SO3_KR + 3] = s.kr
    a[G_SO3_KW:G_SO3_KW + 3] = s.kw
    a[G_SO3_HEIGHT_SRC] = HEIGHT_SONAR if s.height_source == "sonar" else HEIGHT_OPTITRACK
    a[G_SO3_LEAD_W] = s.motor_lead_rad_s
    # the so3 follower inverts the rotor model: nominal (mean) gains, like the hover feed-forward
    a[G_VEH_MASS] = vehicle.mass_kg
    a[G_VEH_JXX], a[G_VEH_JYY], a[G_VEH_JZZ] = vehicle.jxx_kgm2, vehicle.jyy_kgm2, vehicle.jzz_kgm2
    a[G_VEH_K] = sum(m.thrust_gain_n for m in vehicle.motors) / 4.0
    a[G_VEH_KYAW] = sum(m.torque_gain_nm for m in vehicle.motors) / 4.0
    a[G_VEH_ARM] = vehicle.arm_length_m
    return a
