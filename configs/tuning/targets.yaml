# What `qball tune` designs each loop to (sim/control/tuning.py TuningTargets).  Margins are read on the
# linearized loops of sim/control/stability.py flying the vehicle identified from the flights; every proposal
# must also pass the station's interlocks (configs/server.yaml interlocks: phase_margin_min_deg 5, gain_margin_min_db 1).
height:
  crossover_rad_s: null        # null: the crossover the current gains have on the vehicle file (the design's)
  phase_margin_min_deg: 35.0
  gain_margin_min_db: 6.0
attitude:                      # roll and pitch, the inner loop
  crossover_rad_s: null
  crossover_tolerance: 2.0     # within x2 of the target: the position design chooses among them by the predicted flight
  phase_margin_min_deg: 30.0
  gain_margin_min_db: 6.0
heading:
  crossover_rad_s: null
  phase_margin_min_deg: 35.0
  gain_margin_min_db: 6.0
position:                      # x and y: the waypoint loop (Quanser PID or the cascade)
  phase_margin_min_deg: 30.0   # the shipped Quanser gains have 7.2 deg on the Qball file
  gain_margin_min_db: 3.0
  # candidate gains: the current ones times each of these factors (every combination is checked on the
  # margins, and those that pass are flown in the simulator on the identified vehicle)
  kp_factors: [0.4, 0.6, 0.8, 1.0]
  kd_factors: [0.5, 0.7, 1.0, 1.4]
  ki_factors: [0.5, 1.0, 2.0, 4.0]
  max_flights: 60              # at most this many candidates flown (evenly over those that pass)
# the attitude knob: the LQR weight r (controller quanser) or a common scale of the inner PID's gains (pid),
# times each of these; those crossing over within the tolerance with the margins go on to the position design
inner_r_factors: [2.0, 1.0, 0.3, 0.1, 0.05, 0.02]
inner_pid_factors: [0.7, 1.0, 1.4, 2.0]
scale_range: [0.25, 4.0]       # height and heading: a common scale of the PID's gains, searched within ...
scale_steps: 49                # ... log-spaced
prediction:                    # the simulated flight that predicts tracking
  mission: scenario1
  seed: 0
  max_cross_track_weight: 0.5  # a candidate's score: RMS + this x max cross-track error, m
excitation:                    # below these a loop is not tuned (the flight cannot show its response)
  min_position_step_m: 0.2     # the x or y set point moves by at least this
  min_height_step_m: 0.2       # the height set point moves by at least this (a take-off counts)
  min_yaw_step_rad: 0.17       # the heading set point moves by at least this (10 deg) ...
  min_yaw_rate_rms_rad_s: 0.05 # ... or the yaw rate's RMS in flight is at least this
  min_attitude_rate_rms_rad_s: 0.05   # roll and pitch rates' RMS in flight
