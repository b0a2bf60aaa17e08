"""The 6DOF equations of motion of a multirotor (model.md, any airframe of sim/airframe.py), compiled with numba.

Pure functions on flat arrays (layout in `sim/layout.py`): no I/O, no globals.
`derivatives` is the continuous model; `step` advances one fixed step with
explicit Euler (the thesis' Simulink ode1) or RK4 and applies the floor
constraint; `step_batch` steps N independent vehicles.

Inputs held over a step: the motor commands `u` (one per rotor, in the order and
native unit of the vehicle file; sim/airframe.py) and an external force `f_ext`
in W (wind and gusts, N).  The rotors come from the parameter vector: hub
positions, spins, thrust and torque polynomials, bandwidths (sim/layout.py).
"""
import math

import numpy as np
from numba import njit

from sim import layout as L
from sim.airframe import MAX_ROTORS, POLY_TERMS
from sim.rotation import rotmat_from_euler_into, rotmat_from_quat_into

GROUND_EPS_M = 1e-9  # below this height the vehicle is in contact with the floor


@njit(cache=True, error_model="numpy")
def battery_voltage(energy_drawn_j, p):
    """Open-circuit pack voltage, falling linearly with the energy drawn (V)."""
    frac = energy_drawn_j / p[L.E_CAP]
    if frac > 1.0:
        frac = 1.0
    return p[L.V_FULL] - (p[L.V_FULL] - p[L.V_EMPTY]) * frac


@njit(cache=True, error_model="numpy")
def ground_effect_factor(z, p):
    """Thrust multiplier 1/(1 - (R/(4h))^2), h = z + rotor height, h >= R/2 (diagnosis.md)."""
    R = p[L.GE_RADIUS]
    if R <= 0.0:
        return 1.0
    h = z + p[L.ROTOR_H]
    if h < 0.5 * R:
        h = 0.5 * R
    r = R / (4.0 * h)
    return 1.0 / (1.0 - r * r)


@njit(cache=True, error_model="numpy")
def thrust_scale(x, p):
    """Thrust and torque multiplier from the battery voltage: (V/V_ref)^n (diagnosis.md battery_sag)."""
    n = p[L.BAT_EXP]
    if n == 0.0:
        return 1.0
    return (battery_voltage(x[L.E], p) / p[L.V_REF]) ** n


@njit(cache=True, error_model="numpy")
def rotor_thrust(i, v, p):
    """Thrust of rotor i (N, along body +z) at motor state v, before the battery and ground-effect factors."""
    k = L.THRUST_C + POLY_TERMS * i
    return (p[k] + v * (p[k + 1] + v * (p[k + 2] + v * p[k + 3]))) * p[L.ROT_GAIN + i]


@njit(cache=True, error_model="numpy")
def rotor_torque(i, v, p):
    """Reaction-torque magnitude of rotor i (N m) at motor state v, before the battery factor."""
    k = L.TORQUE_C + POLY_TERMS * i
    return (p[k] + v * (p[k + 1] + v * (p[k + 2] + v * p[k + 3]))) * p[L.ROT_GAIN + i]


@njit(cache=True, error_model="numpy")
def thrust_axis(x, p):
    """The body z axis in W (the third column of the body-to-world rotation), without building the matrix."""
    if p[L.KINEMATICS] == L.KIN_THESIS:
        cph, sph = math.cos(x[L.Q0]), math.sin(x[L.Q0])
        cth, sth = math.cos(x[L.Q1]), math.sin(x[L.Q1])
        cps, sps = math.cos(x[L.Q2]), math.sin(x[L.Q2])
        return cph * sth * cps + sph * sps, cph * sth * sps - sph * cps, cph * cth
    w, qx, qy, qz = x[L.Q0], x[L.Q1], x[L.Q2], x[L.Q3]
    return 2.0 * (qx * qz + w * qy), 2.0 * (qy * qz - w * qx), 1.0 - 2.0 * (qx * qx + qy * qy)


@njit(cache=True, error_model="numpy")
def rotation(x, p):
    """Body-to-world rotation matrix of the state's attitude (a new 3x3 array)."""
    R = np.empty((3, 3))
    rotation_into(x, p, R)
    return R


@njit(cache=True, error_model="numpy")
def rotation_into(x, p, R):
    """Write the body-to-world rotation matrix of the state's attitude into R (3, 3): no allocation."""
    if p[L.KINEMATICS] == L.KIN_THESIS:
        rotmat_from_euler_into(x[L.Q0], x[L.Q1], x[L.Q2], R)
    else:
        rotmat_from_quat_into(x[L.Q0], x[L.Q1], x[L.Q2], x[L.Q3], R)


@njit(cache=True, error_model="numpy")
def derivatives(x, u, f_ext, p, xd):
    """Write dx/dt into xd for state x, motor commands u (one per rotor) and external force f_ext (3, N, in W)."""
    # rotors: first-order lag on the saturated command above idle (eq. 20-21); thrust along body +z at the hub
    # (x_i, y_i) gives the moments (y_i F, -x_i F); the reaction torque acts against the spin
    s = thrust_scale(x, p)
    ge = ground_effect_factor(x[L.Z], p)
    T = 0.0
    Lm = 0.0
    Mm = 0.0
    Nm = 0.0
    power = 0.0
    fx_arm = 0.0      # sum of F_i x_i and F_i y_i (the rotors' in-plane drag at their hubs)
    fy_arm = 0.0
    for i in range(int(p[L.NROT])):
        ui = u[i]
        if ui < p[L.PWM_MIN]:
            ui = p[L.PWM_MIN]
        elif ui > p[L.PWM_MAX]:
            ui = p[L.PWM_MAX]
        c = ui - p[L.IDLE]
        if c < 0.0:
            c = 0.0
        xd[L.V1 + i] = p[L.ROT_W + i] * (c - x[L.V1 + i])
        v = max(x[L.V1 + i], 0.0)
        F = rotor_thrust(i, v, p) * s * ge
        T += F
        Lm += p[L.ROT_Y + i] * F
        Mm -= p[L.ROT_X + i] * F
        Nm -= p[L.ROT_SPIN + i] * (rotor_torque(i, v, p) * s)
        fx_arm += p[L.ROT_X + i] * F
        fy_arm += p[L.ROT_Y + i] * F
        # battery: electrical power from momentum theory, P = c * F^1.5 per rotor
        power += F * math.sqrt(F)
    for i in range(int(p[L.NROT]), MAX_ROTORS):
        xd[L.V1 + i] = 0.0
    xd[L.E] = p[L.P_IDLE] + p[L.P_COEFF] * power

    # translation (eq. 3-7): thrust along body z, gravity, drag and external force in W
    bx, by, bz = thrust_axis(x, p)
    m = p[L.MASS]
    vx, vy, vz = x[L.VX], x[L.VY], x[L.VZ]
    ax = (bx * T + f_ext[0] - p[L.DRAG_XY] * vx) / m
    ay = (by * T + f_ext[1] - p[L.DRAG_XY] * vy) / m
    az = (bz * T + f_ext[2] - p[L.DRAG_Z] * vz) / m - p[L.G]

    # rotation (eq. 11, with gyroscopic terms); thrust moments about the CG at (dx, dy, 0)
    Lm -= p[L.CG_DY] * T
    Mm += p[L.CG_DX] * T
    h = p[L.DRAG_H]
    if h != 0.0:
        # the drag acts at (0, 0, h) in B (rotor drag at the rotor hubs): moment r x F_B = (-h F_By, h F_Bx, 0)
        R = rotation(x, p)
        fwx, fwy, fwz = -p[L.DRAG_XY] * vx, -p[L.DRAG_XY] * vy, -p[L.DRAG_Z] * vz
        Lm -= h * (R[0, 1] * fwx + R[1, 1] * fwy + R[2, 1] * fwz)
        Mm += h * (R[0, 0] * fwx + R[1, 0] * fwy + R[2, 0] * fwz)
    jx, jy, jz = p[L.JXX], p[L.JYY], p[L.JZZ]
    wp, wq, wr = x[L.P], x[L.Q], x[L.R]
    # aerodynamics outside the thesis model (layout: rate_damp .. hub_drag; all 0 in the thesis' vehicle)
    Lm += (p[L.RATE_DAMP] + p[L.FLAP_DAMP] * T) * wp
    Mm += (p[L.RATE_DAMP + 1] + p[L.FLAP_DAMP + 1] * T) * wq
    Nm += (p[L.RATE_DAMP + 2] + p[L.FLAP_DAMP + 2] * T) * wr
    k_hub = p[L.HUB_DRAG]
    if (k_hub != 0.0 or p[L.TV_DRAG] != 0.0 or p[L.TV_DRAG + 1] != 0.0 or p[L.TV_DRAG + 2] != 0.0
            or p[L.VEL_DRAG_B] != 0.0 or p[L.VEL_DRAG_B + 1] != 0.0 or p[L.VEL_DRAG_B + 2] != 0.0):
        Rb = rotation(x, p)
        vb0 = Rb[0, 0] * vx + Rb[1, 0] * vy + Rb[2, 0] * vz
        vb1 = Rb[0, 1] * vx + Rb[1, 1] * vy + Rb[2, 1] * vz
        vb2 = Rb[0, 2] * vx + Rb[1, 2] * vy + Rb[2, 2] * vz
        fb0 = (p[L.TV_DRAG] * T + p[L.VEL_DRAG_B]) * vb0 - k_hub * (T * vb0 - wr * fy_arm)
        fb1 = (p[L.TV_DRAG + 1] * T + p[L.VEL_DRAG_B + 1]) * vb1 - k_hub * (T * vb1 + wr * fx_arm)
        fb2 = (p[L.TV_DRAG + 2] * T + p[L.VEL_DRAG_B + 2]) * vb2
        ax += (Rb[0, 0] * fb0 + Rb[0, 1] * fb1 + Rb[0, 2] * fb2) / m
        ay += (Rb[1, 0] * fb0 + Rb[1, 1] * fb1 + Rb[1, 2] * fb2) / m
        az += (Rb[2, 0] * fb0 + Rb[2, 1] * fb1 + Rb[2, 2] * fb2) / m
    pd = Lm / jx + wq * wr * (jy - jz) / jx
    qd = Mm / jy + wp * wr * (jz - jx) / jy
    rd = Nm / jz + wp * wq * (jx - jy) / jz

    # floor: resting on it, the normal force and friction cancel what would push it down
    if x[L.Z] <= GROUND_EPS_M and vz <= 0.0 and az <= 0.0:
        ax = 0.0
        ay = 0.0
        az = 0.0
        pd = 0.0
        qd = 0.0
        rd = 0.0

    xd[L.X] = vx
    xd[L.Y] = vy
    xd[L.Z] = vz
    xd[L.VX] = ax
    xd[L.VY] = ay
    xd[L.VZ] = az
    xd[L.P] = pd
    xd[L.Q] = qd
    xd[L.R] = rd

    if p[L.KINEMATICS] == L.KIN_THESIS:
        # thesis eq. 10: Euler rates equal body rates near hover
        xd[L.Q0] = wp
        xd[L.Q1] = wq
        xd[L.Q2] = wr
        xd[L.Q3] = 0.0
    else:
        qw, qx, qy, qz = x[L.Q0], x[L.Q1], x[L.Q2], x[L.Q3]
        xd[L.Q0] = 0.5 * (-qx * wp - qy * wq - qz * wr)
        xd[L.Q1] = 0.5 * (qw * wp + qy * wr - qz * wq)
        xd[L.Q2] = 0.5 * (qw * wq + qz * wp - qx * wr)
        xd[L.Q3] = 0.5 * (qw * wr + qx * wq - qy * wp)


@njit(cache=True, error_model="numpy")
def _constrain(x, p):
    """Renormalise the quaternion and apply the floor: no sinking, no bouncing."""
    if p[L.KINEMATICS] != L.KIN_THESIS:
        n = math.sqrt(x[L.Q0] ** 2 + x[L.Q1] ** 2 + x[L.Q2] ** 2 + x[L.Q3] ** 2)
        for i in range(4):
            x[L.Q0 + i] /= n
    if x[L.Z] < 0.0:
        x[L.Z] = 0.0
        if x[L.VZ] < 0.0:
            # touch-down is perfectly inelastic; the cage sits level on the floor
            x[L.VX] = 0.0
            x[L.VY] = 0.0
            x[L.VZ] = 0.0
            x[L.P] = 0.0
            x[L.Q] = 0.0
            x[L.R] = 0.0
            _level(x, p)


@njit(cache=True, error_model="numpy")
def _level(x, p):
    """Keep the heading, zero roll and pitch."""
    if p[L.KINEMATICS] == L.KIN_THESIS:
        x[L.Q0] = 0.0
        x[L.Q1] = 0.0
        return
    w, qx, qy, qz = x[L.Q0], x[L.Q1], x[L.Q2], x[L.Q3]
    psi = math.atan2(2.0 * (w * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    x[L.Q0] = math.cos(0.5 * psi)
    x[L.Q1] = 0.0
    x[L.Q2] = 0.0
    x[L.Q3] = math.sin(0.5 * psi)


@njit(cache=True, error_model="numpy")
def step_ws(x, u, f_ext, p, dt, method, ws):
    """step() with a caller-owned workspace ws (5, NX): no allocation, for batches."""
    n = x.shape[0]
    k1, k2, k3, k4, xt = ws[0], ws[1], ws[2], ws[3], ws[4]
    derivatives(x, u, f_ext, p, k1)
    if method == L.EULER:
        for i in range(n):
            x[i] += dt * k1[i]
    else:
        for i in range(n):
            xt[i] = x[i] + 0.5 * dt * k1[i]
        derivatives(xt, u, f_ext, p, k2)
        for i in range(n):
            xt[i] = x[i] + 0.5 * dt * k2[i]
        derivatives(xt, u, f_ext, p, k3)
        for i in range(n):
            xt[i] = x[i] + dt * k3[i]
        derivatives(xt, u, f_ext, p, k4)
        for i in range(n):
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    _constrain(x, p)


@njit(cache=True, error_model="numpy")
def step(x, u, f_ext, p, dt, method):
    """Advance x in place by dt (s) with method EULER (0) or RK4 (1); return dx/dt at the start."""
    ws = np.empty((5, x.shape[0]))
    step_ws(x, u, f_ext, p, dt, method, ws)
    return ws[0].copy()


@njit(cache=True, error_model="numpy")
def step_batch(X, U, F_ext, Pm, dt, method, n_steps):
    """Step N vehicles n_steps times: X (N, NX) in place, U (N, n_rotors), F_ext (N, 3), Pm (N, NP)."""
    ws = np.empty((5, X.shape[1]))
    for _ in range(n_steps):
        for j in range(X.shape[0]):
            step_ws(X[j], U[j], F_ext[j], Pm[j], dt, method, ws)


@njit(cache=True, error_model="numpy")
def simulate(x, U, f_ext, p, dt, method):
    """Open-loop run: apply U[k] (n_steps, n_rotors) in turn; return the states (n_steps + 1, NX)."""
    out = np.empty((U.shape[0] + 1, x.shape[0]))
    ws = np.empty((5, x.shape[0]))
    out[0] = x
    for k in range(U.shape[0]):
        step_ws(x, U[k], f_ext, p, dt, method, ws)
        out[k + 1] = x
    return out
