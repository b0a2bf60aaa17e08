# The thesis' lab setup (appendix A, link.md): the ground station is the QuaRC Stream Server on
# tcpip://localhost:18005, the Qball's onboard model the Stream Client.  Both directions are fixed-size
# vectors of float64, no header, in this byte order; the onboard model must use exactly these layouts.
# Names are recording columns (recording.md) where the field is one: SI units, radians, W = x North,
# y West, z Up.  min/max are plausibility limits: a message with any value outside them (or NaN where
# nan_ok is not set) is rejected whole, counted, and never flown on.
name: thesis
description: >
  Qball-X4 with the ground station running the waypoint state machine (backend/link/vehicle.py):
  the host sends joystick, Optitrack pose and position/height/heading commands; the Qball sends its
  appendix B telemetry.  The last telemetry field, emulated, is 1 from `qball emulate`, 0 from a vehicle.
byte_order: little
host_uri: tcpip://localhost:18005

host_to_qball:            # ground station -> Qball, at the control rate
  rate_hz: 200.0
  message_bytes: 200      # 25 doubles: what the onboard model's Stream Client block receives
  fields:
    - {name: throttle_stick, min: 0.0, max: 1.0}                    # joystick throttle, 0..1
    - {name: roll_stick, min: -1.0, max: 1.0}
    - {name: pitch_stick, min: -1.0, max: 1.0}
    - {name: yaw_stick, min: -1.0, max: 1.0}
    - {name: mocap_x, min: -10.0, max: 10.0, nan_ok: true, unit: m}  # Optitrack trackable in W; NaN = lost
    - {name: mocap_y, min: -10.0, max: 10.0, nan_ok: true, unit: m}
    - {name: mocap_z, min: -1.0, max: 10.0, nan_ok: true, unit: m}
    - {name: mocap_roll, min: -3.2, max: 3.2, nan_ok: true, unit: rad}
    - {name: mocap_pitch, min: -3.2, max: 3.2, nan_ok: true, unit: rad}
    - {name: mocap_yaw, min: -3.2, max: 3.2, nan_ok: true, unit: rad}
    - {name: mocap_valid, min: 0.0, max: 1.0}                       # 1 while the trackable is tracked
    - {name: cmd_x, min: -10.0, max: 10.0, unit: m}                  # position command in W
    - {name: cmd_y, min: -10.0, max: 10.0, unit: m}
    - {name: cmd_z, min: 0.0, max: 10.0, unit: m}                    # height command above the floor
    - {name: cmd_yaw, min: -3.2, max: 3.2, unit: rad}                # heading command
    - {name: cmd_vx, min: -5.0, max: 5.0, unit: m/s}                 # trajectory feed-forward (mode 1), else 0
    - {name: cmd_vy, min: -5.0, max: 5.0, unit: m/s}
    - {name: cmd_vz, min: -5.0, max: 5.0, unit: m/s}
    - {name: cmd_ax, min: -20.0, max: 20.0, unit: m/s^2}
    - {name: cmd_ay, min: -20.0, max: 20.0, unit: m/s^2}
    - {name: cmd_az, min: -20.0, max: 20.0, unit: m/s^2}
    - {name: mode, min: 0.0, max: 1.0}                               # 0 = set-points (waypoint controllers), 1 = trajectory (follower)
    - {name: land, min: 0.0, max: 1.0}                               # 1 = land now (hold position, descend)
    - {name: abort, min: 0.0, max: 1.0}                              # 1 = motors off now
    - {name: fsm_state, min: 0.0, max: 7.0}                          # the station's state machine (0..7, waypoints.py)

qball_to_host:            # Qball -> ground station: appendix B telemetry, one message per control period
  rate_hz: 200.0
  message_bytes: 296      # 37 doubles
  fields:
    - {name: t, min: 0.0, max: 1.0e6, unit: s}                       # vehicle time
    - {name: pwm1, min: 0.0, max: 1.0}                               # rotor 1 rear, 2 front, 3 left, 4 right
    - {name: pwm2, min: 0.0, max: 1.0}
    - {name: pwm3, min: 0.0, max: 1.0}
    - {name: pwm4, min: 0.0, max: 1.0}
    - {name: gyro_x, min: -5.0, max: 5.0, unit: rad/s}
    - {name: gyro_y, min: -5.0, max: 5.0, unit: rad/s}
    - {name: gyro_z, min: -5.0, max: 5.0, unit: rad/s}
    - {name: acc_x, min: -100.0, max: 100.0, unit: m/s^2}            # touch-down impacts exceed 20 m/s^2
    - {name: acc_y, min: -100.0, max: 100.0, unit: m/s^2}
    - {name: acc_z, min: -100.0, max: 100.0, unit: m/s^2}
    - {name: mag_heading, min: -3.2, max: 3.2, unit: rad}
    - {name: battery_v, min: 0.0, max: 20.0, unit: V}
    - {name: sonar, min: 0.0, max: 7.0, unit: m}
    - {name: est_roll, min: -3.2, max: 3.2, unit: rad}               # complementary filter
    - {name: est_pitch, min: -3.2, max: 3.2, unit: rad}
    - {name: cmd_roll, min: -3.2, max: 3.2, unit: rad}
    - {name: cmd_pitch, min: -3.2, max: 3.2, unit: rad}
    - {name: cmd_x, min: -10.0, max: 10.0, unit: m}                  # what the vehicle is flying to
    - {name: cmd_y, min: -10.0, max: 10.0, unit: m}
    - {name: cmd_z, min: -1.0, max: 10.0, unit: m}
    - {name: cmd_z_sigmoid, min: -1.0, max: 10.0, unit: m}
    - {name: mocap_x, min: -10.0, max: 10.0, nan_ok: true, unit: m}
    - {name: mocap_y, min: -10.0, max: 10.0, nan_ok: true, unit: m}
    - {name: mocap_z, min: -1.0, max: 10.0, nan_ok: true, unit: m}
    - {name: mocap_roll, min: -3.2, max: 3.2, nan_ok: true, unit: rad}
    - {name: mocap_pitch, min: -3.2, max: 3.2, nan_ok: true, unit: rad}
    - {name: mocap_yaw, min: -3.2, max: 3.2, nan_ok: true, unit: rad}
    - {name: flag_mocap_lost, min: 0.0, max: 1.0}
    - {name: flag_link_timeout, min: 0.0, max: 1.0}
    - {name: flag_land, min: 0.0, max: 1.0}
    - {name: u_th, min: -1.0, max: 1.0}                              # duty increments of the four channels
    - {name: u_roll, min: -1.0, max: 1.0}
    - {name: u_pitch, min: -1.0, max: 1.0}
    - {name: u_yaw, min: -1.0, max: 1.0}
    - {name: fsm_state, min: 0.0, max: 7.0}                          # the onboard state machine
    - {name: emulated, min: 0.0, max: 1.0}                           # 1 = `qball emulate`, not a vehicle

timing:                   # wall-clock seconds (a --rate-factor k divides them by k)
  watchdog_s: 0.2             # no valid telemetry (or commands, onboard) this long -> link lost -> land
  connect_timeout_s: 1.0
  backoff_initial_s: 0.05     # reconnect waits 0.05, 0.1, 0.2, ... s
  backoff_factor: 2.0
  backoff_max_s: 2.0
  peer_idle_timeout_s: 1.0    # a silent peer is dropped so the vehicle can reconnect
  poll_interval_s: 0.01
  tx_buffer_messages: 50      # 0.25 s of commands at 200 Hz
  mismatch_window: 40
  mismatch_min_messages: 10
  mismatch_fraction: 0.5
  residue_check: true
  loop_max_lag_s: 0.1
  gains_ack_timeout_s: 2.0    # a gain change not reported in force by the vehicle after this is an error
  pose_hold_s: 0.05           # onboard: the pose of the last command is held this long, then "not tracked"
  tx_max_age_s: 0.05          # a command is sent at most this long after the station's loop set it: a stalled
                              # loop (or a command it cannot encode) goes silent, never a stale command that
                              # keeps the vehicle's watchdog fed; land and abort are kept sent
  mismatch_min_bad_fields: 3  # misaligned messages garble several fields; one or two are a sensor glitch
  mismatch_clear_messages: 5  # a mismatch judged on implausible values clears after 5 plausible messages in a
                              # row: a short glitch of a few sensors costs the messages it touched, and 25 ms
  command_refusal_hold_s: 1.0 # /health stays red this long after a command had to be refused or replaced
