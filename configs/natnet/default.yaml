# The lab's Optitrack (Motive) data stream, as `qball serve --natnet HOST[:PORT]` reads it and
# `qball emulate --natnet-out HOST:PORT` serves it (backend/natnet/).  One file per lab: copy it and
# pass --natnet-config FILE.
name: thesis_lab
description: >
  The thesis' lab (appendix A): Motive on the ground station, Y up, the horizontal axes as the
  scenario missions describe them: Optitrack z points South (-x in W), x points East (-y in W).
stream:
  command_port: 1510          # Motive's defaults (Streaming pane)
  data_port: 1511
  multicast: false            # unicast: Motive sends each frame to every connected client
  multicast_group: 239.255.42.99
  interface: null             # local address the client binds to (and joins the multicast group on);
                              # null: the one that routes to Motive. Frames are taken only from Motive's
                              # address (--natnet HOST), on its command or data port.
  keepalive_s: 1.0
  natnet_version: [4, 1, 0, 0]
rigid_body: 1                 # the vehicle's trackable: its streaming ID (vehicles A-D: 1-4) or its Motive name
stale_s: 0.05                 # a pose older than this (5 frames at 100 Hz) goes up the link as "not tracked";
                              # with none for the state machine's mocap_timeout_s (0.5 s) the vehicle lands
frame:
  # W = x North, y West, z Up.  Each W axis as a signed Optitrack axis: W x = -z, W y = -x, W z = +y.
  w_from_optitrack: ["-z", "-x", "+y"]
  origin_in_w_m: [0.0, 0.0, 0.0]   # Motive's origin (the calibration square) at the centre of the flight area
plausibility:                 # every frame is judged before it is flown on (backend/natnet/gate.py)
  acquire_frames: 10          # consistent frames in a row before the pose is trusted
  max_speed_m_s: 3.0          # the Qball's fastest; a frame implying more is refused
  max_step_m: 0.05            # jump allowed beyond max_speed_m_s x the time since the last trusted frame
  max_yaw_rate_rad_s: 6.0
  max_yaw_step_rad: 0.2
  prediction_tolerance_m: 0.05  # from the prediction (last pose, velocity, the acceleration its attitude gives)
  accel_uncertainty_m_s2: 4.0 # the prediction's tolerance grows by 1/2 a t^2 without a trusted frame
  velocity_time_constant_s: 0.05
  divergence_window_s: 0.25   # frames arrive but none is plausible this long: failsafe, the vehicle lands
  divergence_refused_fraction: 0.3  # more of the window's frames refused: two streams for one body, failsafe
  imu_velocity_tolerance_m_s: 0.5   # track's velocity change beyond the attitude's over the window: failsafe
  stamp_lead_max_s: 0.05      # frames timed by Motive's stamps while these run no further ahead of arrival
  report_hold_s: 2.0          # /health warns this long after a refused frame or a foreign sender
  bounds_margin_m: 0.5        # outside the lab's bounds (server settings view.lab_bounds_m) by more: refused
emulator:                     # `qball emulate --natnet-out`: rate, latency and noise are the sensor config's mocap:
  server_name: qball emulate
  rigid_body_name: Qball
  rigid_body_id: 1
  natnet_version: [4, 1, 0, 0]
  clock_hz: 10000000
  client_timeout_s: 5.0
