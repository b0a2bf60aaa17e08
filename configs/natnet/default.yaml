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
  interface: 0.0.0.0          # local address that joins the multicast group
  keepalive_s: 1.0
  natnet_version: [4, 1, 0, 0]
rigid_body: 1                 # the vehicle's trackable: its streaming ID (vehicles A-D: 1-4) or its Motive name
stale_s: 0.05                 # a pose older than this (5 frames at 100 Hz) goes up the link as "not tracked";
                              # with none for the state machine's mocap_timeout_s (0.5 s) the vehicle lands
frame:
  # W = x North, y West, z Up.  Each W axis as a signed Optitrack axis: W x = -z, W y = -x, W z = +y.
  w_from_optitrack: ["-z", "-x", "+y"]
  origin_in_w_m: [0.0, 0.0, 0.0]   # Motive's origin (the calibration square) at the centre of the flight area
emulator:                     # `qball emulate --natnet-out`: rate, latency and noise are the sensor config's mocap:
  server_name: qball emulate
  rigid_body_name: Qball
  rigid_body_id: 1
  natnet_version: [4, 1, 0, 0]
  clock_hz: 10000000
  client_timeout_s: 5.0
