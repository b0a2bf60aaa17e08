"""Slot layout of the flight software's memory array (estimator states, integrators, filters).

The onboard software keeps all its state in one float64 array so the compiled
tick is a pure function of (inputs, memory) -> (outputs, memory).
"""
# estimator
M_PHI, M_THETA = 0, 1            # complementary-filter roll and pitch, rad
M_XF, M_YF = 2, 3                # filtered-derivative states of the Optitrack x, y, m
M_VX, M_VY = 4, 5                # estimated horizontal velocity in W, m/s
M_HF, M_VZ = 6, 7                # sonar derivative filter state, m; estimated climb rate, m/s
M_POS_X, M_POS_Y, M_YAW = 8, 9, 10   # last valid Optitrack x, y (m) and yaw (rad)
M_HEIGHT = 11                    # last sonar height, m
M_MOCAP_AGE = 12                 # time since the last valid Optitrack sample, s
M_INIT = 13                      # 1 once the estimator has seen its first sample
# outer loops
M_IX, M_IY = 14, 15              # position (Quanser) or velocity (cascade) integrators, in W
M_IH = 16                        # height integrator (duty, already times ki)
M_SIG_FROM, M_SIG_TO, M_SIG_T = 17, 18, 19   # sigmoid modifier: from, to (m), time since the step (s)
M_H_CMD = 20                     # height command after the sigmoid, m
# inner loops
M_S_PHI, M_S_THETA = 21, 22      # LQR integral of the angle error, rad s
M_V_PHI, M_V_THETA = 23, 24      # actuator model states of the roll and pitch channels, duty
M_I_PHI, M_I_THETA = 25, 26      # inner PID integrators, duty
# command conditioning
M_CMD_X, M_CMD_Y = 27, 28        # rate-limited position commands, m
M_CMD_INIT = 29
# outputs kept for the log
M_CMD_ROLL, M_CMD_PITCH = 30, 31
M_U_TH, M_U_PHI, M_U_THETA, M_U_PSI = 32, 33, 34, 35
# trajectory followers (guidance source 1)
M_FOLLOW = 36                    # 1 while a follower flew the previous tick
M_FI_X, M_FI_Y = 37, 38          # pid follower integrators (already times ki), m/s^2, W
M_SO3_IX, M_SO3_IY, M_SO3_IZ = 39, 40, 41   # so3 follower integrators (already times ki), N, W
M_POS_Z, M_ZF, M_VZ_MC = 42, 43, 44          # last valid Optitrack z (m), its derivative filter state (m), rate (m/s)
M_ZMC_INIT = 45                  # 1 once the Optitrack-z filter has seen a valid sample
M_LEAD = 46                      # so3 motor-lag lead filters, one per mixer channel (th, phi, theta, psi), duty
NM = 50
