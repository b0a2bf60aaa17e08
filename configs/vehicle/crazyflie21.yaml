# Bitcraze Crazyflie 2.1: 27 g nano quadrotor, X layout, four 7 mm brushed coreless motors, 1S LiPo.
# Body frame x forward, y left, z up (Bitcraze "The Coordinate System of the Crazyflie 2.x",
# bitcraze/bitcraze-website src/documentation/system/platform/cf2-coordinate-system.md).
# Sources:
#  [F]  J. Foerster, "System Identification of the Crazyflie 2.0 Nano Quadrocopter", BSc thesis,
#       ETH Zurich (IDSC), 2015, doi:10.3929/ethz-b-000214143. We did not read the PDF itself. Its numbers
#       come from repositories that copy them: bitcraze/crazyflie-firmware (src/modules/src/controller/
#       controller_lee.c: J; src/platform/interface/platform_defaults.h: THRUST2TORQUE) and many simulators
#       (find_string "2.130295e-11", "1.563383e-5"). One unattributed note quotes the section numbers:
#       thrust eq. 3.3, torque eq. 3.5, transfer function H2 eq. 3.16, summary table p. 57.
#  [DS] Bitcraze Crazyflie 2.1 datasheet, bitcraze/hardware src/products/crazyflie-2_1/datasheet/index.md
#       (takeoff weight 27 g until commit 516b267, 2025-06-02, 29 g since then; 92x92x29 mm; BMI088 + BMP388;
#       7 min flight; 250 mAh battery) and its drawing crazyflie_2_1-measurements.png (M1..M4 positions).
#  [FW] bitcraze/crazyflie-firmware @ 2a18fc29 (2026-08): platform_defaults_cf2.h (ARM_LENGTH 0.046 m,
#       PID_VEL_ROLL_MAX 20 deg, PID_VEL_THRUST_BASE 36000), power_distribution_quadrotor.c (mixer signs).
#  [PR] Propellers: bitcraze/bitcraze-website src/products/propellers-47-17.md ("47-17 rotate CCW, mount on
#       M1 and M3; 47-17R rotate CW, M2 and M4") and src/images/getting-started/cf2_props.png (same sense
#       for the stock 2.1 props).
name: crazyflie21
mass_kg: 0.027        # [F] and [DS] (27 g until 2025; the datasheet now says 29 g, the firmware's CF_MASS is 0.029)
jxx_kgm2: 1.6571710e-5   # [F] diagonal; controller_lee.c: J = {16.571710e-6, 16.655602e-6, 29.261652e-6}
jyy_kgm2: 1.6655602e-5   # [F]; the products of inertia (about 0.8e-6, 0.7e-6, 1.8e-6) are dropped: the schema is diagonal
jzz_kgm2: 2.9261652e-5   # [F]
gravity_m_s2: 9.81
pwm_min: 0.0          # motor.m1..m4 range, uint16 (firmware log group "motor")
pwm_max: 65535.0
idle: 0.0             # brushed motors: no idle spin, thrust starts at command 0
command_unit: "PWM counts (0..65535)"
rotor_plane_height_m: 0.028  # [DS] height 29 mm incl. motor-mount feet; the props sit at the top (estimate)
# Drag height: a quadrotor's horizontal drag is mostly rotor drag (the blades' induced drag and flapping), which
# acts at the rotor hubs [MKC], above the CG: it also pitches and rolls the vehicle, M = (0, 0, h) x F_drag,B.
# Start value from the geometry: the rotor plane 28 mm above the floor, the CG (PCB, battery on top, motors)
# about 13 mm above it (estimate), h = 0.015 m; `qball calibrate` fits it with the rotation's dynamics.
#  [MKC] R. Mahony, V. Kumar, P. Corke, "Multirotor Aerial Vehicles: Modeling, Estimation, and Control of
#        Quadrotor", IEEE Robotics & Automation Magazine 19(3), 2012, doi:10.1109/MRA.2012.2206474 (rotor drag
#        and blade flapping act at the rotor hub, its offset from the CG gives a moment).
drag_height_m: 0.015
radius_m: 0.07        # rotor hub at 0.046 m [FW] + prop radius 0.0231 m (gym-pybullet-drones cf2x.urdf prop_radius)
max_tilt_deg: 20.0    # [FW] PID_VEL_ROLL_MAX = PID_VEL_PITCH_MAX = 20 deg, the stock position controller's limit
sensors: [imu, mocap, battery]   # [DS] BMI088 + BMP388 only: no magnetometer (the 2.0's MPU9250 had one), no sonar
battery_file: battery_crazyflie21.yaml
sensors_file: ../sensors/crazyflie21.yaml
gains_file: ../gains/crazyflie21.yaml
# Geometry: ARM_LENGTH 0.046 m from the centre to each motor [FW], diagonal motor-to-motor 92 mm [DS], so
# x = y = 0.046 / sqrt(2) = 0.0325 m. The PCB arm tips are 80 mm apart on the diagonal [DS drawing]; the motor
# mounts add about 6 mm at each end. Numbering [DS drawing, PR]: M1 front-right, M2 back-right, M3 back-left,
# M4 front-left. M1 and M3 spin CCW, M2 and M4 CW, seen from above. Check against the firmware mixer: yaw torque
# is added to M2 and M4 (power_distribution_quadrotor.c), so their reaction torque is +z and they spin CW.
# Thrust [F] eq. 3.3, per rotor, command u in 0..65535 (duty at the motor, battery not compensated):
#   F = 2.130295e-11 u^2 + 1.032633e-6 u + 5.484560e-4 N.
# The constant 5.48e-4 N is dropped (c0 = 0: a stopped motor gives no thrust). It is 0.83 % of the 27 g hover
# thrust per rotor (0.06622 N) and 0.34 % of the thrust at full command (0.1597 N).
# Hover per rotor, F(u) = m g / 4 = 0.027 * 9.81 / 4 = 0.06622 N: u = 36,556 counts (0.558 of full scale);
# 36,344 with c0 kept; 38,421 at 29 g. Cross-checks: the firmware's hover thrust base is 36000 [FW
# PID_VEL_THRUST_BASE]; gym-pybullet-drones' kf = 3.16e-10 with PWM2RPM 0.2685 u + 4070.3 gives 38,755.
# Thrust/weight at full command = 4 * 0.1592 / 0.2649 = 2.40.
# Voltage: this is a duty-cycle fit, so it holds at the voltage it was measured at (see battery_crazyflie21.yaml).
# Torque: the separate fit is [F] eq. 3.5, tau = 0.005964552 F + 1.563383e-5 N m (THRUST2TORQUE in the firmware).
# With c0 dropped, its offset is dropped too (4.0 % of the hover torque, 3.95e-4 N m), so tau = 0.005964552 * F(u).
# Motor lag: [F] H2(z) = 7.2345374e-8 / (1 - 0.9695404 z^-1) at Ts = 0.002 s gives tau_m = -Ts / ln(0.9695404)
# = 0.0647 s, bandwidth 15.47 rad/s (same as the continuous pole A = -15.4666 in public code citing Foerster).
# H1 (0.9745210) gives 0.077 s. rotorpy uses tau_m = 0.072 s (spencerfolk/rotorpy rotorpy/vehicles/
# crazyflie_params.py). Bitcraze's 2015 blog (bitcraze.io/category/crazyflie/page/36) shows a step from 0 to
# 25k rpm taking about 180 ms, which is about 3 tau.
# log_name: the firmware's motor name in its logs (motor.m1..m4, pwm.m1_pwm..m4_pwm; NanoBench motor_motor_m1..m4),
# the same M1..M4 as the drawing [DS] (motors.c MOTOR_M1..M4); sim/readers/ maps log columns to rotors by it.
rotors:               # Bitcraze numbering M1..M4, in that order
  - {name: M1 front-right, position_m: [0.0325, -0.0325, 0.0],  spin: ccw, thrust_n: [0.0, 1.032633e-6, 2.130295e-11], torque_nm: [0.0, 6.159193e-9, 1.270626e-13], bandwidth_rad_s: 15.47, log_name: m1}
  - {name: M2 back-right,  position_m: [-0.0325, -0.0325, 0.0], spin: cw,  thrust_n: [0.0, 1.032633e-6, 2.130295e-11], torque_nm: [0.0, 6.159193e-9, 1.270626e-13], bandwidth_rad_s: 15.47, log_name: m2}
  - {name: M3 back-left,   position_m: [-0.0325, 0.0325, 0.0],  spin: ccw, thrust_n: [0.0, 1.032633e-6, 2.130295e-11], torque_nm: [0.0, 6.159193e-9, 1.270626e-13], bandwidth_rad_s: 15.47, log_name: m3}
  - {name: M4 front-left,  position_m: [0.0325, 0.0325, 0.0],   spin: cw,  thrust_n: [0.0, 1.032633e-6, 2.130295e-11], torque_nm: [0.0, 6.159193e-9, 1.270626e-13], bandwidth_rad_s: 15.47, log_name: m4}
# The firmware's mixer (crazyflie-firmware src/modules/src/power_distribution_quadrotor.c, legacy
# powerDistribution: r = roll / 2, p = pitch / 2; m1 = T - r + p + yaw, m2 = T - r - p - yaw,
# m3 = T + r - p + yaw, m4 = T + r + p - yaw, each limited to 0..65535). CrazyPAD's controller logs carry
# controller.cmd_thrust/roll/pitch/yaw (controller_pid.c: the values handed to it) but no motor.mK: the
# readers rebuild motor.mK with it (before battery compensation) and say so.
log_mixer:
  inputs: [controller.cmd_thrust, controller.cmd_roll, controller.cmd_pitch, controller.cmd_yaw]
  rotors:
    - [1.0, -0.5,  0.5,  1.0]
    - [1.0, -0.5, -0.5, -1.0]
    - [1.0,  0.5, -0.5,  1.0]
    - [1.0,  0.5,  0.5, -1.0]
  source: crazyflie-firmware power_distribution_quadrotor.c (legacy)
