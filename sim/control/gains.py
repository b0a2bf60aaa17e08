"""Controller gains and limits: the typed config (`configs/gains/`) and the flat array the loop reads.

Gains are data.  The compiled loop reads them from one float64 array, so a
live change is a whole new array swapped in between two control ticks: it is
never seen half-applied, and a value rejected by validation never reaches it.
"""
from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from sim.airframe import MAX_ROTORS
from sim.config import CONFIG_DIR, VehicleConfig, _Strict, load
from sim.layout import Layout
from sim.control.lqr import attitude_lqr_gain


class Limits(_Strict):
    climit: float = Field(gt=0, description="roll/pitch command increment limit, command unit")
    vlimit: float = Field(gt=0, le=5.0, description="horizontal velocity limit, m/s")
    vlimith: float = Field(gt=0, le=5.0, description="height velocity limit, m/s")
    limit_height_rate: bool = False
    tlimit: float = Field(gt=0, le=0.8, description="roll/pitch command limit, rad")


class PositionGains(_Strict):
    kp: float = Field(ge=0, le=10, description="rad per m")
    ki: float = Field(ge=0, le=10, description="rad per m s")
    kd: float = Field(gt=0, le=10, description="rad per m/s")
    integrator_limit_rad: float = Field(ge=0, le=0.8)


class CascadeGains(_Strict):
    kpos: float = Field(gt=0, le=20, description="(m/s) per m")
    kv_p: float = Field(ge=0, le=10, description="rad per m/s")
    kv_i: float = Field(ge=0, le=10, description="rad per m")
    integrator_limit_rad: float = Field(ge=0, le=0.8)
    inner_kp: float = Field(ge=0, description="command unit per rad")
    inner_ki: float = Field(ge=0, description="command unit per rad s")
    inner_kd: float = Field(ge=0, description="command unit per rad/s")
    inner_integrator_limit: float = Field(ge=0, description="command unit")


class HeadingGains(_Strict):
    kp: float = Field(ge=0, description="command unit per rad")
    kd: float = Field(ge=0, description="command unit per rad/s")
    limit: float = Field(gt=0, description="command unit")


class HeightGains(_Strict):
    kp: float = Field(ge=0, description="command unit per m")
    ki: float = Field(ge=0, description="command unit per m s")
    kd: float = Field(ge=0, description="command unit per m/s")
    ki_takeoff: float = Field(ge=0)
    ki_landing: float = Field(ge=0)
    integrator_limit: float = Field(ge=0)
    sigmoid_time_s: float = Field(gt=0, le=30)
    hover_feedforward: bool = True


class LqrWeights(_Strict):
    q: list[Annotated[float, Field(ge=0, le=1e12)]] = Field(min_length=4, max_length=4, description="diag Q for [angle, rate, actuator, integral]")
    r: float = Field(gt=0)

    def model_post_init(self, _ctx):
        for i, v in enumerate(self.q):
            if v < 0:
                raise ValueError(f"q[{i}] must be >= 0")


class EstimatorGains(_Strict):
    cf_time_constant_s: float = Field(ge=0.02, le=100)
    velocity_filter_rad_s: float = Field(ge=0.01, le=300)
    sonar_filter_rad_s: float = Field(ge=0.01, le=300)


class FollowerPidGains(_Strict):
    """Cichella-style follower (gnc.md eq. 73-74): a_cmd = a_ref + kp e + kd e_dot (+ ki int e), then flatness."""

    kp: float = Field(ge=0, le=100, description="(m/s^2) per m of position error")
    kd: float = Field(ge=0, le=100, description="(m/s^2) per m/s of velocity error")
    ki: float = Field(ge=0, le=100, description="(m/s^2) per m s of integrated position error")
    integrator_limit_m_s2: float = Field(ge=0, le=10, description="clamp of ki * integral, m/s^2")


class So3Gains(_Strict):
    """Geometric tracking controller on SO(3) (Lee, Leok, McClamroch 2010); W frame, body rates."""

    kx: float = Field(gt=0, le=1000, description="N per m of position error")
    kv: float = Field(gt=0, le=1000, description="N per m/s of velocity error")
    ki: float = Field(ge=0, le=1000, description="N per m s of integrated position error (not in Lee 2010: trims model error)")
    integrator_limit_n: float = Field(ge=0, le=100, description="clamp of ki * integral, N per axis")
    kr: list[Annotated[float, Field(le=100)]] = Field(min_length=3, max_length=3, description="N m per rad of attitude error, body x, y, z")
    kw: list[Annotated[float, Field(le=100)]] = Field(min_length=3, max_length=3, description="N m per rad/s of rate error, body x, y, z")
    height_source: Literal["sonar", "optitrack"] = "sonar"
    motor_lead_rad_s: float = Field(ge=0, le=1000, description="lead filter moving the motor lag pole to this bandwidth, "
                                                      "rad/s (0: off); must exceed the motor bandwidth")

    def model_post_init(self, _ctx):
        for name in ("kr", "kw"):
            for i, v in enumerate(getattr(self, name)):
                if not v > 0:
                    raise ValueError(f"{name}[{i}] must be > 0")


class ReplanSettings(_Strict):
    """The update switch of the IDVD architecture (thesis Fig. 62), run by the ground side (sim/planning/fly.py)."""

    enabled: bool = True
    threshold_m: float = Field(gt=0, le=10, description="re-plan when |measured - reference position| exceeds this, m")
    check_period_s: float = Field(ge=0.005, le=10, description="how often the discrepancy is tested, s")
    min_interval_s: float = Field(ge=0, le=600, description="no new re-plan sooner than this after the last one, s")
    max_replans: int = Field(ge=0, le=100, description="re-plans allowed per manoeuvre")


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


def gains_header(g: GainsConfig) -> str:
    """The gains as one line of compact JSON: a recording's `# gains:` header (recording.md), so two flights'
    gains compare side by side; `GainsConfig.model_validate_json` reads it back."""
    return g.model_dump_json()


def gains_for(vehicle: VehicleConfig) -> GainsConfig:
    """The gains the vehicle file names (`gains_file`), else the Qball-X4's default."""
    return load_gains(vehicle.gains_file)


# ----------------------------------------------------------------- the flat gains array
GAINS = Layout("gains", [
    ("controller", "0 quanser, 1 pid"),
    ("climit", "duty"), ("vlimit", "m/s"), ("vlimith", "m/s"), ("limit_h_rate", "0/1"), ("tlimit", "rad"),
    ("pos_kp", ""), ("pos_ki", ""), ("pos_kd", ""), ("pos_ilim", ""),
    ("cas_kpos", ""), ("cas_kvp", ""), ("cas_kvi", ""), ("cas_ilim", ""),
    ("in_kp", ""), ("in_ki", ""), ("in_kd", ""), ("in_ilim", ""),
    ("hdg_kp", ""), ("hdg_kd", ""), ("hdg_lim", ""),
    ("h_kp", ""), ("h_ki", ""), ("h_kd", ""), ("h_ki_to", ""), ("h_ki_land", ""), ("h_ilim", ""), ("h_sig_t", "s"),
    ("h_ff", "hover thrust channel (0: no feed-forward), command above idle"),
    ("lqr_roll", 4, "[k_angle, k_rate, k_actuator, k_integral]"), ("lqr_pitch", 4, ""),
    ("cf_tau", "s"), ("vel_w", "rad/s"), ("son_w", "rad/s"),
    ("motor_w", "actuator model bandwidth for the v estimate, rad/s"),
    # trajectory followers (guidance source 1)
    ("follower", "0 pid (Cichella, eq. 73-74), 1 so3 (Lee 2010)"),
    ("fol_kp", ""), ("fol_kd", ""), ("fol_ki", ""), ("fol_ilim", ""),
    ("so3_kx", ""), ("so3_kv", ""), ("so3_ki", ""), ("so3_ilim", ""),
    ("so3_kr", 3, "N m per rad, body x, y, z"), ("so3_kw", 3, "N m per rad/s"),
    ("so3_height_src", "0 sonar, 1 Optitrack"),
    ("so3_lead_w", "motor-lag lead filter bandwidth, rad/s (0 off)"),
    # the flight software's (nominal) vehicle model, from the vehicle config and its airframe
    ("veh_mass", "kg"), ("veh_jxx", "kg m^2"), ("veh_jyy", ""), ("veh_jzz", ""),
    ("veh_nrot", "rotors"), ("veh_idle", "command at which thrust starts"),
    ("veh_pwm_min", "command range"), ("veh_pwm_max", ""),
    ("veh_height_src", "0 sonar, 1 motion capture (a vehicle without sonar)"),
    ("veh_hover", "thrust channel at hover, command above idle"),
    ("mix", MAX_ROTORS * 4, "mixer row of rotor i at MIX + 4 i: per unit (thrust, roll, pitch, yaw) channel"),
    ("ch_inv", 16, "inverse channel gain (4 x 4, row-major): channels per unit (thrust N, Mx, My, Mz N m)"),
])
GAINS.export(globals(), prefix="G_", size_name="NG")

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
    af = vehicle.airframe
    a[G_H_FF] = af.hover_channel if z.hover_feedforward else 0.0
    q, r = g.inner_lqr.q, g.inner_lqr.r
    a[G_LQR_ROLL:G_LQR_ROLL + 4] = attitude_lqr_gain(vehicle, "roll", q, r)
    a[G_LQR_PITCH:G_LQR_PITCH + 4] = attitude_lqr_gain(vehicle, "pitch", q, r)
    e = g.estimator
    a[G_CF_TAU], a[G_VEL_W], a[G_SON_W] = e.cf_time_constant_s, e.velocity_filter_rad_s, e.sonar_filter_rad_s
    a[G_MOTOR_W] = af.mean_bandwidth_rad_s
    tr = g.trajectory
    a[G_FOLLOWER] = FOLLOWER_PID if tr.follower == "pid" else FOLLOWER_SO3
    f = tr.pid
    a[G_FOL_KP], a[G_FOL_KD], a[G_FOL_KI], a[G_FOL_ILIM] = f.kp, f.kd, f.ki, f.integrator_limit_m_s2
    s = tr.so3
    a[G_SO3_KX], a[G_SO3_KV], a[G_SO3_KI], a[G_SO3_ILIM] = s.kx, s.kv, s.ki, s.integrator_limit_n
    a[G_SO3_KR:G_SO3_KR + 3] = s.kr
    a[G_SO3_KW:G_SO3_KW + 3] = s.kw
    # without a sonar the height can only come from the motion capture
    a[G_SO3_HEIGHT_SRC] = HEIGHT_SONAR if (s.height_source == "sonar" and vehicle.has_sonar) else HEIGHT_OPTITRACK
    a[G_SO3_LEAD_W] = s.motor_lead_rad_s
    # the flight software's vehicle model: nominal values (the so3 follower inverts it, the mixer uses it)
    a[G_VEH_MASS] = vehicle.mass_kg
    a[G_VEH_JXX], a[G_VEH_JYY], a[G_VEH_JZZ] = vehicle.jxx_kgm2, vehicle.jyy_kgm2, vehicle.jzz_kgm2
    a[G_VEH_NROT] = vehicle.n_rotors
    a[G_VEH_IDLE], a[G_VEH_PWM_MIN], a[G_VEH_PWM_MAX] = vehicle.idle_command, vehicle.pwm_min, vehicle.pwm_max
    a[G_VEH_HEIGHT_SRC] = HEIGHT_SONAR if vehicle.has_sonar else HEIGHT_OPTITRACK
    a[G_VEH_HOVER] = af.hover_channel
    a[G_MIX:G_MIX + 4 * vehicle.n_rotors] = af.mixer.ravel()
    a[G_CH_INV:G_CH_INV + 16] = af.channel_gain_inv.ravel()
    return a
