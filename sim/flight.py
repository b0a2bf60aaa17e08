"""One simulated flight: vehicle + sensors + onboard flight software, ticked at 200 Hz.

`tick` (compiled) is the whole loop of one control period: sample the sensors
at the current state, estimate, run the state machine and the controllers, mix
to PWM, log the row, then advance the plant by one step with that PWM.  It is
a pure function of its arrays, so the server, the emulator, the tests and the
benchmarks all run exactly this code; `Flight` holds the arrays.

With guidance source 1 in flight (a trajectory reference from `set_reference`,
not while taking off or landing) the gains' `trajectory.follower` flies it:
`pid` replaces the position loop by the Cichella follower and the sigmoid +
altitude PID by `altitude_track` (reference height, climb-rate and thrust
feed-forward), over the usual inner loops; `so3` replaces all the loops by the
geometric controller (sim/control/so3.py) and its inverse rotor model.
"""
from __future__ import annotations

import math
import numpy as np
from numba import njit, typeof
from numba.core.typing.typeof import Purpose

from sim import layout as L
from sim import sensors as S
from sim.config import SimConfig, load_sim_config
from sim.control import gains as G
from sim.control import memory as M
from sim.control.altitude import altitude_control, altitude_track, hold_sigmoid_at, sigmoid_command
from sim.control.attitude import lqr_axis, pid_axis
from sim.control.estimator import update as estimator_update
from sim.control.gains import GainsConfig, gains_for, pack_gains
from sim.control.heading import heading_control
from sim.control.mixer import mix
from sim.control.position import follower_control, position_control
from sim.control.so3 import mocap_height_update, motor_lead, so3_control, wrench_to_channels
from sim.dynamics import derivatives, rotation_into, step_ws
from sim.environment import external_force, wind_params
from sim.guidance import waypoints as W
from sim.guidance.waypoints import Waypoint
from sim.layout import NX, ROTORS, Layout, RotorLayout
from sim.rotation import euler_from_rotmat
from sim.sensors import NoiseSource, history_length, measure, sensor_params
from sim.vehicle import initial_state, integrator_code, vehicle_params
from sim.vehicle_protocol import MachineArrays, Vehicle

# The log row (recording.md), declared once: the recording's columns, the compiled writer's offsets (`tick`),
# the telemetry frame (backend/session.py) and the console's rotor labels all come from it.  The rotor blocks
# have one element per rotor of the vehicle file (pwm1..pwmN, true_v1..true_vN, in its rotor order).
LOG_ROW = RotorLayout("log_row", [
    ("t", "time of the tick's start, s"),
    ("pwm", ROTORS, "motor command, the vehicle's native unit"),
    ("gyro_x", "body rates (measured), rad/s"), ("gyro_y", ""), ("gyro_z", ""),
    ("acc_x", "body specific force (measured), m/s^2"), ("acc_y", ""), ("acc_z", ""),
    ("mocap_x", "motion-capture position in W, m (NaN: not tracked)"), ("mocap_y", ""), ("mocap_z", ""),
    ("mocap_roll", "motion-capture attitude, rad"), ("mocap_pitch", ""), ("mocap_yaw", ""),
    ("sonar", "slant range, m"), ("battery_v", "measured battery voltage, V"), ("mag_heading", "rad"),
    ("cmd_x", "commanded position in W, m"), ("cmd_y", ""), ("cmd_z", "commanded height, m"),
    ("cmd_yaw", "commanded heading, rad"), ("cmd_roll", "attitude commands of the position loop, rad"),
    ("cmd_pitch", ""), ("cmd_z_sigmoid", "the height reference after the sigmoid (or the reference flown), m"),
    ("est_roll", "onboard estimates, rad"), ("est_pitch", ""),
    ("est_vx", "m/s"), ("est_vy", ""), ("est_vz", ""),
    ("u_th", "controller channels: thrust, roll, pitch, yaw, native unit"), ("u_roll", ""), ("u_pitch", ""),
    ("u_yaw", ""),
    ("throttle_stick", "operator throttle, 0..1"), ("fsm_state", "state machine (STATE_NAMES)"),
    ("wp_index", "active waypoint"), ("guidance", "0 set-points, 1 trajectory reference"),
    ("flag_mocap_lost", "1 while not tracked"), ("flag_link_timeout", "1 while the link is lost"),
    ("flag_land", "1 landing or landed"), ("land_reason", "LAND_REASONS"),
    ("true_x", "the simulator's truth: position in W, m"), ("true_y", ""), ("true_z", ""),
    ("true_vx", "velocity in W, m/s"), ("true_vy", ""), ("true_vz", ""),
    ("true_roll", "attitude at the tick's start, rad"), ("true_pitch", ""), ("true_yaw", ""),
    ("true_p", "body rates, rad/s"), ("true_q", ""), ("true_r", ""),
    ("true_v", ROTORS, "motor states after the lag, native unit"),
    ("true_battery_v", "V"), ("true_fx_ext", "external force in W (wind), N"), ("true_fy_ext", ""),
])
LOG_ROW.export(globals(), prefix="_LOG_", size_name="_LOG_END")


def log_layout(n_rotors: int = 4) -> Layout:
    """The log row of a vehicle with n_rotors rotors (`LOG_ROW` made concrete)."""
    return LOG_ROW.for_rotors(n_rotors)


def log_columns(n_rotors: int = 4) -> list[str]:
    """The log row's columns for n_rotors rotors (recording.md): `pwm1..pwmN`, `true_v1..true_vN`."""
    return log_layout(n_rotors).names()


def rotor_labels(vehicle) -> list[dict]:
    """Each rotor's motor-command column and its label for a console (sim.config.VehicleConfig): the vehicle
    file's rotor names in its rotor order (`rotor K` where it names none)."""
    cols = [n for n in log_columns(vehicle.n_rotors) if n.startswith("pwm")]
    return [{"column": c, "label": r.name or f"rotor {k + 1}"} for k, (c, r) in enumerate(zip(cols, vehicle.rotors))]


LOG_COLUMNS = tuple(log_columns(4))   # the Qball-X4's (the QuaRC link layouts are written for it)
NLOG = len(LOG_COLUMNS)


@njit(cache=True, inline="always")
def _at(place, nrot):
    """A log slot's index for a vehicle of nrot rotors (RotorLayout.export's (fixed, per_rotor))."""
    return place[0] + place[1] * nrot


@njit(cache=True, error_model="numpy")
def _thrust_ratio(fo, grav):
    """|a_ref + g e_z| / g: the planned thrust over the hover thrust (flatness, idvd.md eq. 50)."""
    ax, ay, az = fo[W.FO_AX_FF], fo[W.FO_AY_FF], fo[W.FO_AZ_FF] + grav
    return math.sqrt(ax * ax + ay * ay + az * az) / grav


@njit(cache=True, error_model="numpy")
def _start_leads(g, m, grav):
    """Lead filters in steady state with the hover command (thrust channel at hover, moments zero)."""
    wf = g[G.G_SO3_LEAD_W]
    for k in range(4):
        m[M.M_LEAD + k] = 0.0
    if wf > 0.0:
        m[M.M_LEAD] = g[G.G_VEH_HOVER] / wf


@njit(cache=True, error_model="numpy")
def _so3_tick(fo, inp, y, grav, g, m, dt):
    """The so3 follower's period: (roll_d, pitch_d, u_th, u_phi, u_theta, u_psi, height ref) from the estimates."""
    pos = np.empty(3)
    vel = np.empty(3)
    pos[0], pos[1] = m[M.M_POS_X], m[M.M_POS_Y]
    vel[0], vel[1] = m[M.M_VX], m[M.M_VY]
    if g[G.G_SO3_HEIGHT_SRC] == G.HEIGHT_OPTITRACK:
        pos[2], vel[2] = m[M.M_POS_Z], m[M.M_VZ_MC]
    else:
        pos[2], vel[2] = m[M.M_HEIGHT], m[M.M_VZ]
    pos_d = np.array([fo[W.FO_CMD_X], fo[W.FO_CMD_Y], fo[W.FO_CMD_H]])
    vel_d = np.array([fo[W.FO_VX_FF], fo[W.FO_VY_FF], inp[W.IN_REF + 5]])
    acc_d = np.array([fo[W.FO_AX_FF], fo[W.FO_AY_FF], fo[W.FO_AZ_FF]])
    rates = np.array([y[S.GYRO_X], y[S.GYRO_Y], y[S.GYRO_Z]])
    f, mx, my, mz, roll_d, pitch_d = so3_control(pos, vel, pos_d, vel_d, acc_d, fo[W.FO_CMD_YAW], m[M.M_PHI],
                                                 m[M.M_THETA], m[M.M_YAW], rates, grav, g, m, dt)
    u_th, u_phi, u_theta, u_psi = wrench_to_channels(f, mx, my, mz, grav, g)
    u_th = motor_lead(u_th, 0, g, m, dt)
    u_phi = motor_lead(u_phi, 1, g, m, dt)
    u_theta = motor_lead(u_theta, 2, g, m, dt)
    u_psi = motor_lead(u_psi, 3, g, m, dt)
    # keep the other loops ready for a hand-over: the LQR's actuator models track these channels,
    # their integrals restart, and the sigmoid waits at the reference height
    wm = g[G.G_MOTOR_W]
    m[M.M_V_PHI] += dt * wm * (u_phi - m[M.M_V_PHI])
    m[M.M_V_THETA] += dt * wm * (u_theta - m[M.M_V_THETA])
    for k in (M.M_S_PHI, M.M_S_THETA, M.M_I_PHI, M.M_I_THETA):
        m[k] = 0.0
    hold_sigmoid_at(pos_d[2], g, m)
    return roll_d, pitch_d, u_th, u_phi, u_theta, u_psi, pos_d[2]


# per-tick scratch of the compiled loop, owned by the caller so a tick allocates nothing
TICK_WS = Layout("tick_workspace", [
    ("xd", NX, "state derivative at the tick's start (the IMU's true acceleration)"),
    ("f_ext", 3, "external force in W, N"), ("fo", W.NFO, "state machine outputs"),
    ("rot", 9, "body-to-world rotation at the tick's start, row-major"),
])
TICK_WS.export(globals(), prefix="_")


def new_workspace() -> tuple[np.ndarray, np.ndarray]:
    """(tick scratch, RK4 workspace (5, NX)) for one vehicle."""
    return np.empty(TICK_WS.size), np.empty((5, NX))


@njit(cache=True, error_model="numpy")
def tick(plant, sensor, world, fsw, noise, log, dt, method):
    """One control period (see module doc).  Returns the number of log values written.

    The arrays of one vehicle, grouped by owner (`Flight.groups`):
      plant  = (x, p, ws, rk)        state, true parameters, tick scratch (TICK_WS), RK4 workspace
      sensor = (sp, hist, ss, y)     sensor parameters, pose history, sensor state, measurements
      world  = (wp, gust)            wind parameters, gust state
      fsw    = (g, m, fp, fm, wps, inp, u)   gains, memory, state machine parameters and memory,
                                             waypoints, operator inputs, motor commands
    noise: this tick's noise row; log: this tick's log row (written; an empty array: none).
    """
    x, p, ws, rk = plant
    sp, hist, ss, y = sensor
    wp, gust = world
    g, m, fp, fm, wps, inp, u = fsw
    xd = ws[_XD:_XD + NX]
    f_ext = ws[_F_EXT:_F_EXT + 3]
    fo = ws[_FO:_FO + W.NFO]
    R = ws[_ROT:_ROT + 9].reshape((3, 3))
    # --- sensors at the current state, with the PWM being applied (true acceleration for the IMU)
    external_force(wp, gust, noise[S.N_GUST], noise[S.N_GUST + 1], f_ext)
    derivatives(x, u, f_ext, p, xd)
    rotation_into(x, p, R)
    phi, theta, psi_true = euler_from_rotmat(R)
    measure(x, xd, R, phi, theta, psi_true, p, sp, hist, ss, noise, y)
    if inp[W.IN_MOCAP_EXT] > 0.5:
        # a vehicle without its own tracker (the real Qball): the pose the ground station sends up the link
        valid = inp[W.IN_MOCAP + 6] > 0.5
        for j in range(6):
            y[S.MOCAP_X + j] = inp[W.IN_MOCAP + j] if valid else math.nan
        y[S.MOCAP_VALID] = 1.0 if valid else 0.0

    # --- onboard flight software
    estimator_update(y, g, m, dt)
    mocap_height_update(y, g, m, dt)
    W.fsm_step(fm, fp, wps, inp, m[M.M_POS_X], m[M.M_POS_Y], m[M.M_HEIGHT], m[M.M_YAW], m[M.M_MOCAP_AGE], dt, fo)
    enabled = fo[W.FO_MOTORS] > 0.5
    phase = int(fo[W.FO_PHASE])
    psi = m[M.M_YAW]
    # guidance source 1 in flight (not taking off or landing): a trajectory follower flies the reference
    following = enabled and phase == 0 and inp[W.IN_GUIDANCE] > 0.5 and fo[W.FO_POS_CTRL] > 0.5
    if following and m[M.M_FOLLOW] == 0.0:
        # entering: the followers' integrators start empty (the reference starts at the hover point)
        for k in (M.M_FI_X, M.M_FI_Y, M.M_SO3_IX, M.M_SO3_IY, M.M_SO3_IZ):
            m[k] = 0.0
        _start_leads(g, m, p[L.G])
    m[M.M_FOLLOW] = 1.0 if following else 0.0
    if following and g[G.G_FOLLOWER] == G.FOLLOWER_SO3:
        roll_c, pitch_c, u_th, u_phi, u_theta, u_psi, h_cmd = _so3_tick(fo, inp, y, p[L.G], g, m, dt)
    elif enabled:
        if following:
            roll_c, pitch_c = follower_control(
                fo[W.FO_CMD_X] - m[M.M_POS_X], fo[W.FO_CMD_Y] - m[M.M_POS_Y],
                fo[W.FO_VX_FF] - m[M.M_VX], fo[W.FO_VY_FF] - m[M.M_VY],
                fo[W.FO_AX_FF], fo[W.FO_AY_FF], fo[W.FO_AZ_FF], psi, p[L.G], g, m, dt)
        elif fo[W.FO_POS_CTRL] > 0.5:
            roll_c, pitch_c = position_control(
                fo[W.FO_CMD_X] - m[M.M_POS_X], fo[W.FO_CMD_Y] - m[M.M_POS_Y], m[M.M_VX], m[M.M_VY],
                fo[W.FO_VX_FF], fo[W.FO_VY_FF], fo[W.FO_AX_FF], fo[W.FO_AY_FF], psi, p[L.G], g, m, dt)
        else:
            roll_c, pitch_c = 0.0, 0.0
        if g[G.G_CONTROLLER] == 0.0:
            u_phi = lqr_axis(m[M.M_PHI], roll_c, y[S.GYRO_X], g, G.G_LQR_ROLL, m, M.M_S_PHI, M.M_V_PHI, dt)
            u_theta = lqr_axis(m[M.M_THETA], pitch_c, y[S.GYRO_Y], g, G.G_LQR_PITCH, m, M.M_S_THETA, M.M_V_THETA, dt)
        else:
            u_phi = pid_axis(m[M.M_PHI], roll_c, y[S.GYRO_X], g, m, M.M_I_PHI, dt)
            u_theta = pid_axis(m[M.M_THETA], pitch_c, y[S.GYRO_Y], g, m, M.M_I_THETA, dt)
        if following:
            # the reference is smooth already: no sigmoid; thrust feed-forward from the reference acceleration
            h_cmd = fo[W.FO_CMD_H]
            hold_sigmoid_at(h_cmd, g, m)
            u_th = altitude_track(h_cmd, inp[W.IN_REF + 5], _thrust_ratio(fo, p[L.G]), m[M.M_HEIGHT], m[M.M_VZ],
                                  g, m, dt, g[G.G_VEH_PWM_MAX] - g[G.G_VEH_IDLE])
        else:
            h_cmd = sigmoid_command(fo[W.FO_CMD_H], g, m, dt)
            u_th = altitude_control(h_cmd, m[M.M_HEIGHT], m[M.M_VZ], phase, g, m, dt, g[G.G_VEH_PWM_MAX] - g[G.G_VEH_IDLE])
        u_psi = heading_control(fo[W.FO_CMD_YAW], psi, y[S.GYRO_Z], g)
    else:
        # motors stopped: integrators and actuator models reset, the sigmoid restarts from the floor
        roll_c = pitch_c = u_phi = u_theta = u_th = u_psi = 0.0
        for k in (M.M_IX, M.M_IY, M.M_IH, M.M_S_PHI, M.M_S_THETA, M.M_V_PHI, M.M_V_THETA, M.M_I_PHI, M.M_I_THETA):
            m[k] = 0.0
        m[M.M_SIG_FROM] = 0.0
        m[M.M_SIG_TO] = 0.0
        m[M.M_H_CMD] = 0.0
        h_cmd = 0.0
    mix(u_th, u_phi, u_theta, u_psi, g, enabled, u)

    # --- log the row of this tick (the true attitude at the tick's start, before the plant step), each value
    # at its slot of LOG_ROW; an empty log array asks for no row (the lockstep batch keeps on-line metrics instead)
    written = 0
    if log.shape[0] > 0:
        nrot = int(p[L.NROT])
        log[_at(_LOG_T, nrot)] = fm[W.FM_T] - dt
        o = _at(_LOG_PWM, nrot)
        for i in range(nrot):
            log[o + i] = u[i]
        log[_at(_LOG_GYRO_X, nrot)] = y[S.GYRO_X]
        log[_at(_LOG_GYRO_Y, nrot)] = y[S.GYRO_Y]
        log[_at(_LOG_GYRO_Z, nrot)] = y[S.GYRO_Z]
        log[_at(_LOG_ACC_X, nrot)] = y[S.ACC_X]
        log[_at(_LOG_ACC_Y, nrot)] = y[S.ACC_Y]
        log[_at(_LOG_ACC_Z, nrot)] = y[S.ACC_Z]
        log[_at(_LOG_MOCAP_X, nrot)] = y[S.MOCAP_X]
        log[_at(_LOG_MOCAP_Y, nrot)] = y[S.MOCAP_Y]
        log[_at(_LOG_MOCAP_Z, nrot)] = y[S.MOCAP_Z]
        log[_at(_LOG_MOCAP_ROLL, nrot)] = y[S.MOCAP_ROLL]
        log[_at(_LOG_MOCAP_PITCH, nrot)] = y[S.MOCAP_PITCH]
        log[_at(_LOG_MOCAP_YAW, nrot)] = y[S.MOCAP_YAW]
        log[_at(_LOG_SONAR, nrot)] = y[S.SONAR]
        log[_at(_LOG_BATTERY_V, nrot)] = y[S.BATTERY_V]
        log[_at(_LOG_MAG_HEADING, nrot)] = y[S.MAG_HEADING]
        log[_at(_LOG_CMD_X, nrot)] = fo[W.FO_CMD_X]
        log[_at(_LOG_CMD_Y, nrot)] = fo[W.FO_CMD_Y]
        log[_at(_LOG_CMD_Z, nrot)] = fo[W.FO_CMD_H]
        log[_at(_LOG_CMD_YAW, nrot)] = fo[W.FO_CMD_YAW]
        log[_at(_LOG_CMD_ROLL, nrot)] = roll_c
        log[_at(_LOG_CMD_PITCH, nrot)] = pitch_c
        log[_at(_LOG_CMD_Z_SIGMOID, nrot)] = h_cmd
        log[_at(_LOG_EST_ROLL, nrot)] = m[M.M_PHI]
        log[_at(_LOG_EST_PITCH, nrot)] = m[M.M_THETA]
        log[_at(_LOG_EST_VX, nrot)] = m[M.M_VX]
        log[_at(_LOG_EST_VY, nrot)] = m[M.M_VY]
        log[_at(_LOG_EST_VZ, nrot)] = m[M.M_VZ]
        log[_at(_LOG_U_TH, nrot)] = u_th
        log[_at(_LOG_U_ROLL, nrot)] = u_phi
        log[_at(_LOG_U_PITCH, nrot)] = u_theta
        log[_at(_LOG_U_YAW, nrot)] = u_psi
        log[_at(_LOG_THROTTLE_STICK, nrot)] = inp[W.IN_THROTTLE]
        st = fm[W.FM_STATE]
        log[_at(_LOG_FSM_STATE, nrot)] = st
        log[_at(_LOG_WP_INDEX, nrot)] = fm[W.FM_WP]
        log[_at(_LOG_GUIDANCE, nrot)] = inp[W.IN_GUIDANCE]
        log[_at(_LOG_FLAG_MOCAP_LOST, nrot)] = 1.0 if y[S.MOCAP_VALID] < 0.5 else 0.0
        log[_at(_LOG_FLAG_LINK_TIMEOUT, nrot)] = 1.0 if inp[W.IN_LINK_TIMEOUT] > 0.5 else 0.0
        log[_at(_LOG_FLAG_LAND, nrot)] = 1.0 if (st == W.ST_LANDING or st == W.ST_LANDED) else 0.0
        log[_at(_LOG_LAND_REASON, nrot)] = fm[W.FM_LAND_REASON]
        log[_at(_LOG_TRUE_X, nrot)] = x[L.X]
        log[_at(_LOG_TRUE_Y, nrot)] = x[L.Y]
        log[_at(_LOG_TRUE_Z, nrot)] = x[L.Z]
        log[_at(_LOG_TRUE_VX, nrot)] = x[L.VX]
        log[_at(_LOG_TRUE_VY, nrot)] = x[L.VY]
        log[_at(_LOG_TRUE_VZ, nrot)] = x[L.VZ]
        log[_at(_LOG_TRUE_ROLL, nrot)] = phi
        log[_at(_LOG_TRUE_PITCH, nrot)] = theta
        log[_at(_LOG_TRUE_YAW, nrot)] = psi_true
        log[_at(_LOG_TRUE_P, nrot)] = x[L.P]
        log[_at(_LOG_TRUE_Q, nrot)] = x[L.Q]
        log[_at(_LOG_TRUE_R, nrot)] = x[L.R]
        o = _at(_LOG_TRUE_V, nrot)
        for i in range(nrot):
            log[o + i] = x[L.V1 + i]
        frac = min(x[L.E] / p[L.E_CAP], 1.0)
        log[_at(_LOG_TRUE_BATTERY_V, nrot)] = p[L.V_FULL] - (p[L.V_FULL] - p[L.V_EMPTY]) * frac
        log[_at(_LOG_TRUE_FX_EXT, nrot)] = f_ext[0]
        log[_at(_LOG_TRUE_FY_EXT, nrot)] = f_ext[1]
        written = _at(_LOG_END, nrot)

    # --- plant: one step with the new PWM
    step_ws(x, u, f_ext, p, dt, method, rk)
    return written


@njit(cache=True, error_model="numpy")
def tick_next(plant, sensor, world, fsw, rows, at, dt, method, log):
    """`tick` on the next noise row of a `NoiseSource` block (rows, cursor at), advancing the cursor; -1 (and
    nothing done) when the block is used up or its cursor retired.  The per-tick path (`Flight.tick`): the noise
    row is taken here, not sliced in Python, and the log row comes last so the other arguments are one tuple."""
    k = at[0]
    if k >= rows.shape[0]:
        return -1
    at[0] = k + 1
    return tick(plant, sensor, world, fsw, rows[k], log, dt, method)


@njit(cache=True, error_model="numpy")
def run_ticks(plant, sensor, world, fsw, noise, log, dt, method):
    """Run noise.shape[0] ticks with constant operator inputs, one log row per tick."""
    for k in range(noise.shape[0]):
        tick(plant, sensor, world, fsw, noise[k], log[k], dt, method)


@njit(cache=True, error_model="numpy")
def run_reference_ticks(plant, sensor, world, fsw, noise, log, dt, method, refs):
    """Like run_ticks, with a trajectory reference per tick: refs (n, 10) rows x, y, z, vx, vy, vz, ax, ay, az, yaw (W)."""
    inp = fsw[5]
    for k in range(noise.shape[0]):
        for i in range(10):
            inp[W.IN_REF + i] = refs[k, i]
        tick(plant, sensor, world, fsw, noise[k], log[k], dt, method)


def _flat(args: tuple) -> list:
    """The objects of tick arguments, the groups' tuples opened."""
    return [b for a in args for b in (a if isinstance(a, tuple) else (a,))]


class Flight(MachineArrays, Vehicle):
    """A simulated vehicle with its onboard flight software; all state in numpy arrays.

    `set_gains` swaps the whole gains array between ticks (atomic); `tick` runs
    one 5 ms period and returns its log row; `run` runs many in compiled code.
    A `Vehicle` (sim/vehicle_protocol.py): the simulator's truth is in its row, a session builds a fresh
    one for each flight, every gain can be changed, it has no link and its own simulated tracker.
    """

    simulated = True
    persistent = False
    gain_paths = None
    mocap = None

    def __init__(self, sim: SimConfig | None = None, gains: GainsConfig | None = None,
                 waypoints: list[Waypoint] | None = None, seed: int = 0, land_at_end: bool = False,
                 fsm=None, start_position=(0.0, 0.0, 0.0), start_yaw_rad: float = 0.0, battery_soc: float = 1.0):
        self.sim = sim or load_sim_config()
        self.gains_cfg = gains or gains_for(self.sim.vehicle)
        self.dt = self.sim.settings.dt_s
        self.p = vehicle_params(self.sim)
        self.method = integrator_code(self.sim)
        self.x = initial_state(self.p, position=start_position, euler=(0.0, 0.0, start_yaw_rad))
        self.x[L.E] = (1.0 - battery_soc) * self.p[L.E_CAP]     # battery_soc: state of charge at the start, 0..1
        self.sp = sensor_params(self.sim)
        self.hist = np.zeros((history_length(self.sp), 6))
        self.ss = np.zeros(S.NSS)
        self.wind = wind_params(self.sim)
        self.gust = np.zeros(2)
        self.g = pack_gains(self.gains_cfg, self.sim.vehicle)
        self.m = np.zeros(M.NM)
        self.fp = W.fsm_params(fsm or W.load_fsm_config(), land_at_end)
        self.fm = np.zeros(W.NFM)
        self.set_waypoints(waypoints or [])
        self.inp = np.zeros(W.NIN)
        self.y = np.zeros(S.NY)
        self.u = np.full(self.sim.vehicle.n_rotors, self.sim.vehicle.pwm_min)
        self.noise = NoiseSource(seed)
        self.log_layout = log_layout(self.sim.vehicle.n_rotors)
        self.columns = self.log_layout.names()
        self.nlog = len(self.columns)
        self.ws, self.rk = new_workspace()

    def groups(self) -> tuple:
        """The tick's grouped arrays (see `tick`); built per call, so a swapped array (gains) is used."""
        return ((self.x, self.p, self.ws, self.rk), (self.sp, self.hist, self.ss, self.y), (self.wind, self.gust),
                (self.g, self.m, self.fp, self.fm, self.wps, self.inp, self.u))

    # ------------------------------------------------------------ operator side
    def set_gains(self, gains: GainsConfig) -> None:
        """Replace all gains at once; takes effect at the next tick."""
        new = pack_gains(gains, self.sim.vehicle)
        self.gains_cfg = gains
        self.g = new

    def set_input(self, name: str, value: float) -> None:
        self.inp[W.INPUT_SLOTS[name]] = float(value)

    def set_mocap(self, pose, valid: bool) -> None:
        """Fly on this motion-capture sample from now on, not the simulated tracker's: pose x, y, z, roll, pitch,
        yaw (W; m, rad).  A vehicle whose ground station reads the Optitrack and sends the pose up its link."""
        self.inp[W.IN_MOCAP_EXT] = 1.0
        self.inp[W.IN_MOCAP:W.IN_MOCAP + 6] = pose
        self.inp[W.IN_MOCAP + 6] = 1.0 if valid else 0.0

    def new_flight(self, waypoints: list[Waypoint]) -> None:
        """The state machine back to Initialize with these waypoints, where the vehicle is (its clock runs on).

        A session arms a simulated flight with a fresh `Flight` instead (`persistent` is False); this is the
        `Vehicle` surface for a caller that keeps one."""
        t = self.fm[W.FM_T]
        self.fm[:] = 0.0
        self.fm[W.FM_T] = t
        for k in (W.IN_THROTTLE, W.IN_LAND, W.IN_ABORT, W.IN_GUIDANCE):
            self.inp[k] = 0.0
        self.set_waypoints(waypoints)

    def measured(self) -> np.ndarray:
        """(2, 3) onboard position and velocity estimates in W (the Optitrack's height and climb rate)."""
        m = self.m
        return np.array([[m[M.M_POS_X], m[M.M_POS_Y], m[M.M_POS_Z]], [m[M.M_VX], m[M.M_VY], m[M.M_VZ_MC]]])

    def health(self) -> None:
        """No link: the embedded simulator."""
        return None

    def close(self) -> None:
        """Nothing to release."""

    # ------------------------------------------------------------ stepping
    def tick(self) -> np.ndarray:
        """One control period; returns the log row (`self.columns`), a fresh array.

        The server's per-tick path (docs/experiments/speed.md, "The per-tick path"): `tick_next`'s compiled
        entry point on the arguments bound once (`_bind_tick`), not numba's dispatcher on fresh tuples each tick."""
        row = np.empty(self.nlog)
        bound = self._tick
        if bound is None or bound[0](*bound[1], row) < 0:
            bound = self._bind_tick()
            bound[0](*bound[1], row)
        return row

    def _tick_arguments(self) -> tuple:
        """`tick_next`'s arguments but the log row, from the arrays this Flight holds now."""
        ns = self.noise
        return (*self.groups(), ns.rows, ns.at, self.dt, self.method)

    def _bind_tick(self) -> tuple:
        """(compiled entry point, arguments) for `tick`, with a noise row ready.

        The entry point is the overload compiled for exactly these arguments' numba types (the dispatcher's
        choice, made once here): calling it skips the dispatcher's typing of every argument, which cost more
        than the tick's physics.  It is bound again whenever one of the arrays is replaced (`__setattr__`:
        `set_gains`, `set_waypoints`, ...) or the noise block is used up."""
        self.noise.reserve(1)
        while True:
            args = self._tick_arguments()
            sig = tuple(typeof(a, Purpose.argument) for a in (*args, np.empty(self.nlog)))
            bound = (tick_next.compile(sig), args)
            object.__setattr__(self, "_tick", bound)
            # an array swapped by another thread while binding: bind again (its own reset may have come first)
            if all(a is b for a, b in zip(_flat(args), _flat(self._tick_arguments()))):
                return bound

    _tick = None                                  # (entry point, arguments) bound by `_bind_tick`

    def __setattr__(self, name, value):
        object.__setattr__(self, name, value)
        if name != "_tick":     # any attribute may be one the tick reads (no list to keep): the next tick binds
            object.__setattr__(self, "_tick", None)   # again, after the new value is in place (none is set per tick)

    def run(self, duration_s: float) -> np.ndarray:
        """Run duration_s with the current inputs; returns the log rows (n, len(self.columns))."""
        n = int(round(duration_s / self.dt))
        log = np.empty((n, self.nlog))
        noise = self.noise.take(n)
        run_ticks(*self.groups(), noise, log, self.dt, self.method)
        return log

    def run_reference(self, refs: np.ndarray) -> np.ndarray:
        """One tick per row of refs (n, 10): the trajectory reference (W; m, m/s, m/s^2, rad) set before each
        tick (x, y, z, vx, vy, vz, ax, ay, az, yaw), other inputs as they are; returns the log rows (n, len(self.columns))."""
        refs = np.ascontiguousarray(refs, dtype=float).reshape(-1, 10)
        n = refs.shape[0]
        log = np.empty((n, self.nlog))
        noise = self.noise.take(n)
        run_reference_ticks(*self.groups(), noise, log, self.dt, self.method, refs)
        return log
