# Rows of the thesis' `qball_data` (1-based, appendix B; docs/spec/model.md) -> recording columns.
# scale converts the frame: Optitrack O (x East, y Up, z South) to W (x North, y West, z Up):
# x_W = -z_O, y_W = -x_O, z_W = y_O.  The logged Optitrack roll has its sign flipped.
variable: qball_data
rate_hz: 200
trim: {throttle_row: 26, throttle_above: 0.1, impact_row: 11, impact_above_m_s2: 20.0}
columns:
  - {name: t, row: 1}
  - {name: pwm1, row: 2}
  - {name: pwm2, row: 3}
  - {name: pwm3, row: 4}
  - {name: pwm4, row: 5}
  - {name: gyro_x, row: 6}
  - {name: gyro_y, row: 7}
  - {name: gyro_z, row: 8}
  - {name: acc_x, row: 9}
  - {name: acc_y, row: 10}
  - {name: acc_z, row: 11}
  - {name: battery_v, row: 15}
  - {name: sonar, row: 16}
  - {name: est_roll, row: 18}
  - {name: est_pitch, row: 19}
  - {name: cmd_roll, row: 20}
  - {name: cmd_pitch, row: 21}
  - {name: mag_heading, row: 25}
  - {name: throttle_stick, row: 26}
  - {name: cmd_x, row: 28, scale: -1.0}
  - {name: cmd_y, row: 27, scale: -1.0}
  - {name: cmd_z, row: 29}
  - {name: mocap_x, row: 32, scale: -1.0}
  - {name: mocap_y, row: 30, scale: -1.0}
  - {name: mocap_z, row: 31}
  - {name: flag_mocap_lost, row: 38}
  - {name: flag_link_timeout, row: 37}
  - {name: flag_land, row: 40}
  - {name: mocap_roll, row: 48, scale: -1.0}
  - {name: mocap_pitch, row: 49}
  - {name: mocap_yaw, row: 50}
  - {name: cmd_z_sigmoid, row: 51}
