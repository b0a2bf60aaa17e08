"""The simulated vehicle: configuration packed into the core's parameter vector, and a state.

`vehicle_params` is where the typed config becomes the flat array the compiled
dynamics read: the airframe's rotors (sim/airframe.py) and the *true*
quantities of the canonical model, i.e. the nominal ones with every effect that
the environment config switches on applied through the effect registry
(sim/effects/).  `initial_state` places the vehicle at rest on the floor.
"""
from __future__ import annotations

import numpy as np

from sim import layout as L
from sim.airframe import POLY_TERMS
from sim.config import SimConfig
from sim.effects import REGISTRY, Quantities, apply_all
from sim.rotation import quat_from_euler


def true_quantities(cfg: SimConfig) -> Quantities:
    """The nominal quantities with the environment's enabled effects applied (their from_config values)."""
    env = cfg.environment
    values = {}
    for name, eff in REGISTRY.items():
        entry = getattr(env, name, None) if eff.config is not None else None
        if entry is not None and entry.enabled:
            values[name] = eff.from_config(entry, cfg)
    return apply_all(Quantities.nominal(cfg), values)    # per-rotor lengths: checked by SimConfig


def vehicle_params(cfg: SimConfig) -> np.ndarray:
    """The parameter vector p (layout.NP) of the *true* vehicle: nominal values with the enabled effects applied."""
    v, bat = cfg.vehicle, cfg.battery
    q = true_quantities(cfg)
    p = np.zeros(L.NP)
    p[L.MASS] = q.mass_kg
    p[L.JXX], p[L.JYY], p[L.JZZ] = q.inertia_kgm2
    p[L.G] = v.gravity_m_s2
    p[L.PWM_MIN], p[L.PWM_MAX] = v.pwm_min, v.pwm_max
    p[L.IDLE] = q.idle
    n = v.n_rotors
    p[L.NROT] = n
    af = v.airframe
    for i in range(n):
        p[L.ROT_X + i], p[L.ROT_Y + i] = af.position_m[i, 0], af.position_m[i, 1]
        p[L.ROT_SPIN + i] = af.spin[i]
        p[L.ROT_GAIN + i] = q.rotor_gain[i]
        p[L.THRUST_C + POLY_TERMS * i:L.THRUST_C + POLY_TERMS * (i + 1)] = af.thrust_poly[i]
        p[L.TORQUE_C + POLY_TERMS * i:L.TORQUE_C + POLY_TERMS * (i + 1)] = af.torque_poly[i]
    p[L.ROT_W:L.ROT_W + n] = q.rotor_bandwidth_rad_s
    p[L.GE_RADIUS] = q.ge_radius_m
    p[L.ROTOR_H] = v.rotor_plane_height_m
    p[L.DRAG_XY], p[L.DRAG_Z] = q.drag_xy, q.drag_z
    p[L.DRAG_H] = v.drag_height_m
    p[L.CG_DX], p[L.CG_DY] = q.cg_xy_m
    p[L.BAT_EXP] = q.battery_exponent
    aero = cfg.environment.aero
    p[L.RATE_DAMP:L.RATE_DAMP + 3] = q.rate_damp
    p[L.FLAP_DAMP:L.FLAP_DAMP + 3] = q.flap_damp - np.asarray(aero.flap_damping_nms_per_rad_per_n)
    p[L.TV_DRAG:L.TV_DRAG + 3] = q.tv_drag
    p[L.VEL_DRAG_B:L.VEL_DRAG_B + 3] = q.vel_drag_b
    p[L.HUB_DRAG] = aero.hub_drag_per_m_s
    p[L.V_FULL], p[L.V_EMPTY], p[L.V_REF] = bat.v_full_v, bat.v_empty_v, bat.v_reference_v
    p[L.E_CAP] = bat.energy_j
    p[L.P_COEFF], p[L.P_IDLE] = bat.power_coeff_w_per_n15, bat.power_idle_w
    p[L.KINEMATICS] = L.KIN_THESIS if cfg.settings.kinematics == "thesis" else L.KIN_QUATERNION
    return p


def integrator_code(cfg: SimConfig) -> int:
    return L.RK4 if cfg.settings.integrator == "rk4" else L.EULER


def initial_state(p: np.ndarray, position=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0),
                  velocity=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0), motors=0.0) -> np.ndarray:
    """State vector (layout.NX): position m in W, Euler angles rad, velocity m/s in W, body rates rad/s."""
    x = np.zeros(L.NX)
    x[L.X:L.Z + 1] = position
    x[L.VX:L.VZ + 1] = velocity
    if p[L.KINEMATICS] == L.KIN_THESIS:
        x[L.Q0:L.Q0 + 3] = euler
    else:
        x[L.Q0:L.Q3 + 1] = quat_from_euler(*euler)
    x[L.P:L.R + 1] = rates
    x[L.V1:L.V1 + int(p[L.NROT])] = motors
    return x
