"""Horizontal outer loops: position error to roll/pitch commands (gnc.md).

Both structures compute a world-frame tilt command c = (c_x, c_y) in rad (about
a desired acceleration over g), then `tilt_to_attitude` rotates it by the
heading: a positive pitch accelerates along body +x, a positive roll along
body -y (model.md).
"""
import math

from numba import njit

from sim.control import gains as G
from sim.control import memory as M


@njit(cache=True)
def _clamp(v, lim):
    return min(max(v, -lim), lim)


@njit(cache=True)
def quanser_axis(err, vel, v_ff, g, m, slot, dt):
    """Quanser PID with velocity limit: kd (sat(kp/kd e, vlimit) + v_ff - v) + ki int e."""
    kp, kd = g[G.G_POS_KP], g[G.G_POS_KD]
    v_des = _clamp(kp / kd * err, g[G.G_VLIMIT]) + v_ff
    lim = g[G.G_POS_ILIM]
    m[slot] = _clamp(m[slot] + g[G.G_POS_KI] * err * dt, lim)
    return kd * (v_des - vel) + m[slot]


@njit(cache=True)
def cascade_axis(err, vel, v_ff, g, m, slot, dt):
    """Proposed cascade: velocity command sat(kpos e, vlimit) + v_ff, then PI on the velocity error."""
    v_des = _clamp(g[G.G_CAS_KPOS] * err, g[G.G_VLIMIT]) + v_ff
    ev = v_des - vel
    m[slot] = _clamp(m[slot] + g[G.G_CAS_KVI] * ev * dt, g[G.G_CAS_ILIM])
    return g[G.G_CAS_KVP] * ev + m[slot]


@njit(cache=True)
def tilt_to_attitude(cx, cy, psi, tlimit):
    """World tilt command (rad) to (roll, pitch) commands in the heading frame, each limited to tlimit."""
    c, s = math.cos(psi), math.sin(psi)
    bx = c * cx + s * cy
    by = -s * cx + c * cy
    return _clamp(-by, tlimit), _clamp(bx, tlimit)


@njit(cache=True)
def position_control(ex, ey, vx, vy, vx_ff, vy_ff, ax_ff, ay_ff, psi, grav, g, m, dt):
    """(roll_cmd, pitch_cmd) in rad from position errors (m) and velocities (m/s) in W.

    vx_ff, vy_ff (m/s) and ax_ff, ay_ff (m/s^2): the reference velocity and
    acceleration of a trajectory (the follower of gnc.md eq. 73-74), 0 for waypoints;
    grav: gravity, m/s^2 (the feed-forward becomes a tilt a/g).
    """
    if g[G.G_CONTROLLER] == 0.0:
        cx = quanser_axis(ex, vx, vx_ff, g, m, M.M_IX, dt)
        cy = quanser_axis(ey, vy, vy_ff, g, m, M.M_IY, dt)
    else:
        cx = cascade_axis(ex, vx, vx_ff, g, m, M.M_IX, dt)
        cy = cascade_axis(ey, vy, vy_ff, g, m, M.M_IY, dt)
    cx += ax_ff / grav
    cy += ay_ff / grav
    return tilt_to_attitude(cx, cy, psi, g[G.G_TLIMIT])
