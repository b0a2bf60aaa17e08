"""Index layout of the flat arrays the compiled physics core works on.

The core (`sim/dynamics.py`, `sim/sensors.py`) is compiled with numba and takes
plain float64 arrays, so the same code runs one vehicle in the server loop and
ten thousand in a Monte Carlo batch.  These constants name the slots.
"""

# ----------------------------------------------------------------- state vector x
X, Y, Z = 0, 1, 2            # position in W (x North, y West, z Up), m; z = 0 is the floor
VX, VY, VZ = 3, 4, 5         # velocity in W, m/s
Q0, Q1, Q2, Q3 = 6, 7, 8, 9  # attitude quaternion (w, x, y, z), body to world.
#                              Thesis kinematics: slots 6, 7, 8 hold phi, theta, psi (rad), slot 9 unused
P, Q, R = 10, 11, 12         # body angular rate (roll, pitch, yaw rate), rad/s
V1 = 13                      # motor states v_1..v_4 (duty above idle, after the lag), slots 13-16
E = 17                       # battery energy drawn, J
NX = 18

# ----------------------------------------------------------------- parameter vector p
MASS = 0            # kg
JXX, JYY, JZZ = 1, 2, 3   # kg m^2
ARM = 4             # m
G = 5               # m/s^2
PWM_MIN, PWM_MAX = 6, 7
IDLE = 8            # duty at which thrust starts (nominally pwm_min)
K1 = 9              # thrust gains K_1..K_4, N per unit duty, slots 9-12
W1 = 13             # motor bandwidths omega_1..omega_4, rad/s, slots 13-16
KY1 = 17            # torque gains K_yaw_1..4, N m per unit duty, slots 17-20
GE_RADIUS = 21      # ground effect R, m (0 = off)
ROTOR_H = 22        # rotor plane above the floor at z = 0, m
DRAG_XY, DRAG_Z = 23, 24  # body drag, N per m/s
CG_DX, CG_DY = 25, 26     # CG offset in B, m
BAT_EXP = 27        # battery sag exponent n (0 = thrust independent of voltage)
V_FULL, V_EMPTY, V_REF = 28, 29, 30  # V
E_CAP = 31          # usable energy, J
P_COEFF = 32        # W per N^1.5 per rotor
P_IDLE = 33         # W
KINEMATICS = 34     # 0 quaternion, 1 thesis small-angle Euler
NP = 35

KIN_QUATERNION = 0.0
KIN_THESIS = 1.0

# ----------------------------------------------------------------- integrators
EULER = 0
RK4 = 1
