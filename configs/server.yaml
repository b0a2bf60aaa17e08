# Ground control station server (`qball serve`). Command-line options override host and ports.
host: 127.0.0.1
port: 8000                  # console + REST API + telemetry WebSocket
viser_port: 8080            # the 3D view (viser), embedded in the console
data_dir: runs/server       # recordings/, missions/, presets/ live under here
operator_token: null        # null: a token is generated at start and printed once
telemetry_rate_hz: 50       # WebSocket telemetry per client
control_lease_s: 60         # an operator's control lapses after this long without a command or heartbeat
analysis_workers: 2         # worker processes for planning, DOP, diagnosis, recording plots (never the loop's)
heavy_requests_max: 4       # recording plots, MCAP exports, CSV downloads at once; more: 503 (backend/heavy.py)
analysis_nice: 10           # their CPU priority below the loop's process (os.nice)
loop_process: true          # the vehicle loops, links and Optitrack in a process of their own (backend/loopproc.py)
api_nice: 5                 # ... and the API process's niceness above the loops' (any user may lower their own)
loop_realtime_priority: 10  # the vehicle loops run real-time (SCHED_FIFO) where permitted; null: normal
full_gc_every_s: 120        # Python's full garbage collection: at most this often, between two ticks
record_tail_s: 2.0          # keep recording this long after landing / abort
flyable_zone:               # the lab's flyable zone (idvd.md lab drawing), W frame
  x_m: [-1.5, 2.0]
  y_m: [-1.5, 1.0]
  height_m: [0.2, 2.0]
interlocks:                 # backend/interlocks.py
  # a gain change must leave every linearized loop (sim/control/stability.py) stable with at least these margins;
  # the shipped Quanser position gains (Table 8) have 7 deg and 1.5 dB (a 0.93 Hz ringing the simulator shows too)
  phase_margin_min_deg: 5.0
  gain_margin_min_db: 1.0
  land_at_mission_end: true # a mission's own land_at_end (true/false) overrides this
  mission_end_hover_s: 3.0  # an IDVD flight hovers this long at its goal, then lands
  low_battery_land: true    # land when the battery stays below health.yaml's critical level
  takeoff_timeout_s: 20.0   # a take-off still short of its height after this long lands (simulated Qball: 5.7-7.2 s to 0.5-2 m)
  zone_edge_tolerance_m: 0.05  # a link vehicle's set-point this close outside the flyable zone is sent on its edge
view:
  trail_s: 20.0             # trail length in the 3D view
  update_hz: 30             # scene updates in the view's "full" mode (chosen in the console: off, low, full)
  low_rate_hz: 5            # ... in its "low rate" mode
  trail_hz: 5               # the trails are re-sent at most this often
  lab_bounds_m: {x: [-3.0, 3.0], y: [-2.0, 2.0], z: [0.0, 2.0]}
console:                    # what the station keeps for its consoles (a reloaded page restores it)
  history_s: 300            # the last minutes of telemetry: charts and ground track
  history_rate_hz: 10
  events_kept: 1000         # the message log, every vehicle's, with who did what
vehicles:                   # the vehicles; `qball serve --vehicles N` starts the first N (default 1); with
                            # --vehicle-kind qball each is a real one: add its link and rigid body here, e.g.
                            # link: {uri: "tcpip://0.0.0.0:18005", peer: 192.168.1.65}, natnet_body: 1
                            # (or the i-th --link / --link-peer / --natnet-body; docs/lab.md)
  - {name: qb1, start_position_m: [0.0, 0.0, 0.0]}
  - {name: qb2, start_position_m: [0.0, -1.0, 0.0]}     # 1 m East of qb1 (y is West)
