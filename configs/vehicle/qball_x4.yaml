# Quanser Qball-X4, Table 4 of the thesis (from the Quanser manual); see docs/spec/model.md.
name: qball_x4
mass_kg: 1.4
jxx_kgm2: 0.03
jyy_kgm2: 0.03
jzz_kgm2: 0.04
gravity_m_s2: 9.81
pwm_min: 0.05            # 1 ms of a 20 ms period: idle
pwm_max: 0.10            # 2 ms: full
command_unit: PWM duty (fraction of the 20 ms period)
rotor_plane_height_m: 0.10   # diagnosis.md ground effect: h = z + 0.10 m
radius_m: 0.3            # cage radius used for obstacle clearance (idvd.md)
max_tilt_deg: 5.0        # attitude limit of the thesis' missions
sensors: [imu, magnetometer, sonar, mocap, battery]
battery_file: battery.yaml
sensors_file: ../sensors/qball_x4.yaml
gains_file: ../gains/default.yaml
# model.md "Rotors": 1 rear, 2 front, 3 left, 4 right at l = 0.2 m; 1 and 2 counter-clockwise seen from above,
# 3 and 4 clockwise; F = K v, tau = K_yaw v with K = 120 N, K_yaw = 4 N m per unit duty, omega = 15 rad/s.
rotors:
  - {name: "1 rear",  position_m: [-0.2, 0.0, 0.0], spin: ccw, thrust_n: [0.0, 120.0], torque_nm: [0.0, 4.0], bandwidth_rad_s: 15.0}
  - {name: "2 front", position_m: [0.2, 0.0, 0.0],  spin: ccw, thrust_n: [0.0, 120.0], torque_nm: [0.0, 4.0], bandwidth_rad_s: 15.0}
  - {name: "3 left",  position_m: [0.0, 0.2, 0.0],  spin: cw,  thrust_n: [0.0, 120.0], torque_nm: [0.0, 4.0], bandwidth_rad_s: 15.0}
  - {name: "4 right", position_m: [0.0, -0.2, 0.0], spin: cw,  thrust_n: [0.0, 120.0], torque_nm: [0.0, 4.0], bandwidth_rad_s: 15.0}
