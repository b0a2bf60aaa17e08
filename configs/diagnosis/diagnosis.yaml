# Settings of `qball diagnose` (sim/diagnosis). Durations in s, heights in m.
# The reasons for each value are in the comments; sim/diagnosis/settings.py validates the file.
filters:
  imu_window_s: 0.10          # Savitzky-Golay window for the gyro derivative and the matched smoothing of
                              # accelerometer and model (0.1 s: noise 0.02 rad/s^2, passes the 2.4 Hz motor lag)
  consistency_window_s: 0.30  # SG window of the motion-capture derivatives (0.5 mm, 1 mrad noise differentiated twice)
  battery_window_s: 2.0       # the voltage moves over minutes; its 10 mV noise is averaged away
  sonar_window_s: 0.30        # 1 cm sonar steps averaged to mm
  physics_rate_hz: 40         # equation-error rows kept for fitting (the 0.1 s smoothing correlates closer rows)
  consistency_rate_hz: 25     # sensor-consistency rows kept for fitting
guards:
  min_duration_s: 10.0        # shorter airborne data cannot separate the effects
  min_airborne_s: 5.0
  gap_factor: 4.5             # a time step this many times the median is a gap in the recording; shorter ones
                              # (up to 3 lost rows) are filled: PWM held, the other signals interpolated
  settle_s: 0.4               # after a gap the motor-state reconstruction restarts: 6 lag time constants
  floor_margin_m: 0.02        # motion-capture height above the resting level below which the vehicle is on the floor
  floor_guard_s: 0.15         # rows this close to touching the floor are dropped (impact, smoothing across it)
  max_mocap_gap_s: 0.30       # motion-capture interpolated across shorter losses only
  sonar_margin_m: 0.03        # sonar within this of its minimum range is clamped, not a reading
selection:
  blocks: 10                  # contiguous time blocks of the blocked cross-validation ...
  max_block_s: 3.0            # ... or more, none longer than 3 s (a transient must not fill one fold alone) ...
  folds: 5                    # ... assigned to folds round-robin, so every fold spans the flight
  guard_s: 0.5                # training rows this close to a held-out block are dropped (autocorrelation)
  prescreen: 4                # candidates ranked by an in-sample fit; the best ones are cross-validated
  max_findings: 4
  min_relative_gain: 0.10     # held-out SSE of the effect's own signals must fall by at least 10 % ...
  min_block_z: 3.0            # ... consistently over the held-out blocks (mean gain / its standard error) ...
  min_parameter_z: 4.0        # ... and a parameter must differ from nominal by this many standard deviations
  parameter_penalty: 10.0     # each parameter costs this much held-out gain (squared noise units, ~ BIC's log N)
  tie_z: 2.5                  # two effects whose held-out gains differ by less than this many standard errors
  tie_fraction: 0.02          # ... or by less than this fraction of the gain are reported as indistinguishable
  max_other_worsening: 0.10   # a fit that worsens another signal's held-out SSE by more than 10 % is no finding
locate:
  window_s: 1.0               # rolling RMS window of the residuals
  threshold: 3.0              # a mismatch: rolling RMS above this many noise standard deviations ...
  min_length_s: 1.0           # ... for at least this long
  merge_s: 2.0                # windows closer than this are one mismatch
  max_per_signal: 3
replay:
  horizon_s: 0.5              # short-horizon open-loop replays of the recorded PWM
  every_s: 1.0
  trim_window_s: 1.0          # replay.with_trim: the vehicle's trim at each start, a state like its rates, from the
                              # model's roll/pitch angular-acceleration residual over the 1 s before it (never after):
                              # half the calibration's trim block, so the estimate is never staler than the slow
                              # moment the calibration is blind to; reported beside the plain replay, not instead
  loop_time_constant_s: 0.167 # replay.with_trim_drift: the trim also drifts over the horizon against the model's
                              # roll/pitch moment low-passed by the closed loop (below the attitude loop's bandwidth
                              # the commands carry the mirror of a disturbance the model lacks): 1/6 s, the inverse
                              # of the Crazyflie firmware's attitude gain (PID_ROLL_KP = PID_PITCH_KP = 6 /s,
                              # platform_defaults_cf2.h); 0 = not computed
  loop_gain_window_s: 0.0     # the share of that moment the loop cancels (0 when the model explains the rotation: a
                              # clean flight has no drift to take), regressed over the airborne rows before each start:
                              # 0 = all of them since take-off (the share is the loop's and the model's, one per
                              # flight, not a state that drifts: more rows, less noise); > 0: the last this many s
  loop_gain_min_evidence_s: 2.5 # no share (the plain trim) with fewer airborne rows than this before a start (B2 rep 2's
                              # first start, 0.17 s after lift-off, replayed at 49 deg with a share from 0.17 s)
calibration:
  trim_block_s: 2.0           # qball calibrate: inertia, motor lag and drag fitted blind to a moment slower than this
parallel:                     # processes for the independent fits (sim/diagnosis/parallel.py); same results at any count
  cli_worker_processes: 0     # qball diagnose/calibrate --jobs default: 0 = one per core, 1 = in process (no pool)
  station_worker_processes: 1 # a diagnosis in the station's (niced) analysis worker starts no pool of its own

discovery:                    # physics the vocabulary lacks (sim/diagnosis/discovery.py, features.py)
  enabled: true               # false: the stage is skipped (qball diagnose --no-discovery)
  max_terms: 3                # per signal, chosen by orthogonal matching pursuit cross-validated over the folds
  min_relative_gain: 0.20     # held-out SSE of the signal falls by 20 % or more (the closed loop correlates the
                              # commands with past sensor noise: a noise-level residual gives 10 % to a lag term) ...
  min_block_z: 3.0            # ... consistently over the held-out blocks ...
  min_parameter_z: 4.0        # ... each coefficient 4 std from zero ...
  parameter_penalty: 10.0     # ... and each term pays 10 squared noise units of held-out gain ...
  min_term_share: 0.02        # ... and 2 % of the signal's held-out squared error
  precedence_z: 2.5           # a term beats a plausible vocabulary finding only when better by 2.5 std errors
  plot_points: 300
  transients:                 # recurring residual windows -> a rotor's thrust loss per window
    smooth_s: 0.1             # the loss estimate is averaged over 0.1 s (4 physics rows)
    threshold_z: 6.0          # a window: the estimate above 6 of its robust noise stds ...
    min_length_s: 0.1         # ... for 0.1 s or longer
    merge_s: 0.15
    min_windows: 3            # recurring: 3 windows or more ...
    max_size_spread: 0.5      # ... of consistent size (std / mean <= 0.5)
    min_loss: 0.05            # and a mean loss of 5 % or more
    exclude_s: 1.0            # the closed loop's recovery after each window: no evidence for the term regression
