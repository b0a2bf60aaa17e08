"""Geometric trajectory follower on SO(3) (Lee, Leok, McClamroch 2010), the alternative to the Cichella PID follower.

Frames and signs (model.md): W is x North, y West, z Up, gravity along -z;
body x forward, y left, z up; R is body-to-world (sim/rotation.py), built from
the onboard attitude estimate (complementary-filter roll and pitch, Optitrack
yaw); body rates are the gyro's.  The thrust acts along body +z, so the
z-down conventions of the paper become, with e_z = (0, 0, 1):

    e_x = p - p_d,  e_v = v - v_d
    F_d = -kx e_x - kv e_v - ki int e_x + m (a_d + g e_z)        desired force, N (W)
    b3_d = F_d / |F_d|,  b1_d = h2 x b3_d / |.|,  b2_d = b3_d x b1_d,  h2 = (-sin psi_d, cos psi_d, 0)
    R_d = [b1_d b2_d b3_d]
    e_R = 1/2 vee(R_d^T R - R^T R_d),  e_W = W - R^T R_d W_d   (W_d = 0: the references are slow)
    M = -kR e_R - kW e_W + W x J W                               body moments, N m
    f = F_d . R e_z                                              collective thrust, N

Then (f, M) goes to the rotors through the inverse of the airframe's channel
gain, linearized at hover (sim/airframe.py; for the Qball-X4 F_i = K v_i,
L = (F3 - F4) l, M = (F1 - F2) l, N = K_yaw/K (F3 + F4 - F1 - F2)), written as
the four mixer channels (`wrench_to_channels`), so the mixer saturates each
command to its range.  The integral term is an addition to
the paper: without it a thrust-model error (battery sag, a weak motor) leaves
a steady height and position offset.
"""
import math

import numpy as np
from numba import njit

from sim import sensors as S
from sim.control import gains as G
from sim.control import memory as M
from sim.rotation import cross, euler_from_rotmat, rotmat_from_euler


@njit(cache=True, error_model="numpy")
def _clamp(v, lim):
    return min(max(v, -lim), lim)


@njit(cache=True, error_model="numpy")
def mocap_height_update(y, g, m, dt):
    """Optitrack height (held when tracking is lost) and its rate through the estimator's w s/(s + w) filter."""
    z = y[S.MOCAP_Z]
    if y[S.MOCAP_VALID] > 0.5 and z == z:
        if m[M.M_ZMC_INIT] == 0.0:
            m[M.M_ZF] = z
            m[M.M_ZMC_INIT] = 1.0
        m[M.M_POS_Z] = z
    w = g[G.G_VEL_W]
    m[M.M_VZ_MC] = w * (m[M.M_POS_Z] - m[M.M_ZF])
    m[M.M_ZF] += dt * m[M.M_VZ_MC]


@njit(cache=True, error_model="numpy")
def desired_attitude(fx, fy, fz, psi_d):
    """R_d (body-to-world) whose b3 is along the desired force and whose Z-Y-X Euler yaw is psi_d (rad).

    (choice) The paper projects b1_c = (cos psi, sin psi, 0) onto the plane normal
    to b3; here b1_d is normal to both b3 and the heading's left axis
    h2 = (-sin psi, cos psi, 0): the same at level, and, when tilted, exactly the
    Euler yaw that the planner's flatness map (idvd.md eq. 50), the Optitrack
    heading and the heading channel use, so R_d is the planned attitude.
    """
    n = math.sqrt(fx * fx + fy * fy + fz * fz)
    b3 = np.array([fx / n, fy / n, fz / n])
    h2 = np.array([-math.sin(psi_d), math.cos(psi_d), 0.0])
    b1 = cross(h2, b3)
    b1 /= math.sqrt(b1[0] ** 2 + b1[1] ** 2 + b1[2] ** 2)
    b2 = cross(b3, b1)
    Rd = np.empty((3, 3))
    for i in range(3):
        Rd[i, 0] = b1[i]
        Rd[i, 1] = b2[i]
        Rd[i, 2] = b3[i]
    return Rd


@njit(cache=True, error_model="numpy")
def attitude_error(R, Rd):
    """e_R = 1/2 vee(R_d^T R - R^T R_d) (rad, body frame)."""
    e = np.zeros(3)
    for k in range(3):      # the three entries of the skew matrix R_d^T R - R^T R_d that vee reads
        e[0] += Rd[k, 2] * R[k, 1] - R[k, 2] * Rd[k, 1]
        e[1] += Rd[k, 0] * R[k, 2] - R[k, 0] * Rd[k, 2]
        e[2] += Rd[k, 1] * R[k, 0] - R[k, 1] * Rd[k, 0]
    return 0.5 * e


@njit(cache=True, error_model="numpy")
def so3_control(pos, vel, pos_d, vel_d, acc_d, psi_d, phi, theta, psi, rates, grav, g, m, dt):
    """One period of the geometric controller.

    pos, vel (m, m/s, W): the onboard position and velocity estimates; pos_d,
    vel_d, acc_d: the reference; psi_d: reference heading (rad); phi, theta, psi:
    the attitude estimate (rad); rates: gyro body rates p, q, r (rad/s).
    Returns (f N, Mx, My, Mz N m, roll_d, pitch_d rad): the wrench and, for the
    log, the Euler angles of R_d.  The desired force's tilt is limited to the
    roll/pitch command limit (limits.tlimit), like the other followers.
    """
    mass = g[G.G_VEH_MASS]
    kx, kv, ki, ilim = g[G.G_SO3_KX], g[G.G_SO3_KV], g[G.G_SO3_KI], g[G.G_SO3_ILIM]
    F = np.empty(3)
    for i in range(3):
        ex = pos[i] - pos_d[i]
        ev = vel[i] - vel_d[i]
        m[M.M_SO3_IX + i] = _clamp(m[M.M_SO3_IX + i] + ki * ex * dt, ilim)
        F[i] = -kx * ex - kv * ev - m[M.M_SO3_IX + i] + mass * acc_d[i]
    F[2] += mass * grav
    # keep clear of free fall (b3_d undefined) and inside the tilt limit
    F[2] = max(F[2], 0.1 * mass * grav)
    h = math.sqrt(F[0] * F[0] + F[1] * F[1])
    h_max = F[2] * math.tan(g[G.G_TLIMIT])
    if h > h_max:
        F[0] *= h_max / h
        F[1] *= h_max / h
    Rd = desired_attitude(F[0], F[1], F[2], psi_d)
    R = rotmat_from_euler(phi, theta, psi)
    eR = attitude_error(R, Rd)
    J = np.array([g[G.G_VEH_JXX], g[G.G_VEH_JYY], g[G.G_VEH_JZZ]])
    JW = J * rates
    gyro = cross(rates, JW)   # W x J W cancels the rigid body's own coupling
    Mb = np.empty(3)
    for i in range(3):
        Mb[i] = -g[G.G_SO3_KR + i] * eR[i] - g[G.G_SO3_KW + i] * rates[i] + gyro[i]
    f = F[0] * R[0, 2] + F[1] * R[1, 2] + F[2] * R[2, 2]
    roll_d, pitch_d, _ = euler_from_rotmat(Rd)
    return f, Mb[0], Mb[1], Mb[2], roll_d, pitch_d


@njit(cache=True, error_model="numpy")
def wrench_to_channels(f, mx, my, mz, grav, g):
    """Inverse rotor model as mixer channels (command above idle): (u_th, u_phi, u_theta, u_psi).

    u = u_hover + G^-1 (w - w_hover), w = (f N, mx, my, mz N m), w_hover = (m g, 0, 0, 0), G the airframe's
    channel gain at hover.  Qball-X4: sum F = 4 K u_th, L = 2 K l u_phi, M = 2 K l u_theta, N = 4 K_yaw u_psi.
    """
    k = G.G_CH_INV
    w0 = f - g[G.G_VEH_MASS] * grav
    return (g[G.G_VEH_HOVER] + g[k] * w0 + g[k + 1] * mx + g[k + 2] * my + g[k + 3] * mz,
            g[k + 4] * w0 + g[k + 5] * mx + g[k + 6] * my + g[k + 7] * mz,
            g[k + 8] * w0 + g[k + 9] * mx + g[k + 10] * my + g[k + 11] * mz,
            g[k + 12] * w0 + g[k + 13] * mx + g[k + 14] * my + g[k + 15] * mz)


@njit(cache=True, error_model="numpy", inline="always")     # called per channel k as a constant (waypoints._enter)
def motor_lead(u, k, g, m, dt):
    """Channel k's command through the lead (s/w + 1)/(s/w_f + 1) (w: motor bandwidth, w_f: lead bandwidth).

    It cancels the motor's first-order lag and puts the pole at w_f instead, so the
    rotor thrust follows the inverse-model command w_f/w times faster; the price
    is w_f/w times more high-frequency command noise.  Written as
    out = (w_f/w) (u - (w_f - w) x) with x' = u - w_f x (unit DC gain).  Off when w_f <= w.
    """
    wf, w = g[G.G_SO3_LEAD_W], g[G.G_MOTOR_W]
    if wf <= w:
        return u
    x = m[M.M_LEAD + k]
    out = wf / w * (u - (wf - w) * x)
    m[M.M_LEAD + k] = x + dt * (u - wf * x)
    return out
