# A generic hexarotor: the Qball-X4's body, battery, sensors and gains on six rotors in a ring, an airframe
# given as data only (no code knows how many rotors a vehicle has). Not a real vehicle: it is the six-rotor case
# of tests/test_airframe.py, kept as a file so that `qball sim --vehicle-file` and `qball serve` fly it and the
# console shows its six motors (tests/test_e2e_rotor_labels.py).
# Rotors: hubs 0.25 m from the centre at 30 + 60 k deg (k = 0..5, counted counter-clockwise from the front-left),
# alternating spins; F = K v with K = 80 N per unit duty each, so six share the weight as the Qball's four do
# with 120 N: hover u - idle = m g / (6 K) = 1.4 * 9.81 / 480 = 0.0286 duty.
name: hexarotor
mass_kg: 1.4
jxx_kgm2: 0.03
jyy_kgm2: 0.03
jzz_kgm2: 0.05
gravity_m_s2: 9.81
pwm_min: 0.05
pwm_max: 0.10
command_unit: PWM duty (fraction of the 20 ms period)
rotor_plane_height_m: 0.10
radius_m: 0.35
max_tilt_deg: 5.0
sensors: [imu, magnetometer, sonar, mocap, battery]
battery_file: battery.yaml
sensors_file: ../sensors/qball_x4.yaml
gains_file: ../gains/default.yaml
rotors:
  - {name: "R1 front-left",  position_m: [0.216506, 0.125, 0.0],   spin: ccw, thrust_n: [0.0, 80.0], torque_nm: [0.0, 2.7], bandwidth_rad_s: 15.0}
  - {name: "R2 left",        position_m: [0.0, 0.25, 0.0],         spin: cw,  thrust_n: [0.0, 80.0], torque_nm: [0.0, 2.7], bandwidth_rad_s: 15.0}
  - {name: "R3 rear-left",   position_m: [-0.216506, 0.125, 0.0],  spin: ccw, thrust_n: [0.0, 80.0], torque_nm: [0.0, 2.7], bandwidth_rad_s: 15.0}
  - {name: "R4 rear-right",  position_m: [-0.216506, -0.125, 0.0], spin: cw,  thrust_n: [0.0, 80.0], torque_nm: [0.0, 2.7], bandwidth_rad_s: 15.0}
  - {name: "R5 right",       position_m: [0.0, -0.25, 0.0],        spin: ccw, thrust_n: [0.0, 80.0], torque_nm: [0.0, 2.7], bandwidth_rad_s: 15.0}
  - {name: "R6 front-right", position_m: [0.216506, -0.125, 0.0],  spin: cw,  thrust_n: [0.0, 80.0], torque_nm: [0.0, 2.7], bandwidth_rad_s: 15.0}
