# The proof set of `qball diagnose generate` (sim/diagnosis/generate.py): closed-loop flights in the simulator
# with one hidden effect (or a pair) at a realistic size, the sensors' default noise, and clean flights.
# `tolerance` is what the tests accept between the true and the estimated parameter (absolute, same units).

mission:                      # one routine test flight for every case: the diagnosis is not told which effect
  name: diagnosis_proof
  description: >
    Low hover (ground effect), climb, move North, move West while turning 90 deg and descending, return while
    turning back, low hover, land.  46 s.
  throttle_up_s: 1.0
  duration_s: 46.0
  land_at_end: true
  waypoints:
    - {x_m: 0.0, y_m: 0.0, height_m: 0.25, wait_s: 5.0}
    - {x_m: 0.0, y_m: 0.0, height_m: 1.0, wait_s: 3.0}
    - {x_m: 1.0, y_m: 0.0, height_m: 1.0, wait_s: 3.0}
    - {x_m: 1.0, y_m: 1.0, height_m: 0.6, heading_deg: 90.0, wait_s: 3.0}
    - {x_m: 0.0, y_m: 0.0, height_m: 0.8, heading_deg: 0.0, wait_s: 3.0}
    - {x_m: 0.0, y_m: 0.0, height_m: 0.3, wait_s: 2.0}

clean_seeds: [101, 102, 103]  # clean flights: sensor noise only, must give no findings
concealment_factor: 1.10      # an effect is concealed when its flight tracks within 10 % of its clean twin ...
concealment_margin_m: 0.005   # ... plus 5 mm (tracking error: RMS of true position minus command, m)

# cases: one per effect of the registry, its proof case (sim/effects/<effect>.py `ProofCase`: values and the
# tolerance the tests accept between the true and the estimated parameter); a `cases:` list here replaces them.

pairs:
  - name: gain_and_ground_effect
    effects: {motor_gain_mismatch: {d1: 0.0, d2: 0.0, d3: -0.07, d4: 0.0}, ground_effect: {radius_m: 0.18}}
    tolerance: {d3: 0.015, radius_m: 0.03}
  - name: wind_and_battery
    effects: {wind: {fx: 0.25, fy: -0.15, gust_std_n: 0.02}, battery_sag: {exponent: 2.0}}
    battery_start_v: 11.6
    tolerance: {fx: 0.03, fy: 0.03, exponent: 0.3}
  - name: height_scale_and_mass
    effects: {mocap_height_scale: {scale: 1.26, offset_m: 0.13}, mass_error: {mass_kg: 1.55}}
    tolerance: {scale: 0.02, offset_m: 0.02, mass_kg: 0.02}

robustness:                               # flown differently from the generator's defaults
  - name: gain_mismatch_pid               # another controller than the one the cases were designed with
    case: motor_gain_mismatch
    gains: {controller: pid}
  - name: wind_noisy_sensors              # twice to four times the default sensor noise
    case: wind
    sensors: {imu: {accel_noise_std_m_s2: 0.1, gyro_noise_std_rad_s: 0.006},
              mocap: {position_noise_std_m: 0.002, attitude_noise_std_rad: 0.003}}
  - name: latency_with_dropouts           # motion-capture losses, 0.5 per second of 0.1 s
    case: mocap_latency
    sensors: {mocap: {dropout_rate_hz: 0.5, dropout_duration_s: 0.1}}
  - name: ground_effect_with_gaps         # rows missing from the log (a radio link hiccup)
    case: ground_effect
    gaps_s: [[14.0, 14.6], [27.0, 28.0]]
  - name: clean_pid_noisy                 # a clean flight with another controller and noisier sensors
    case: clean
    gains: {controller: pid}
    sensors: {imu: {accel_noise_std_m_s2: 0.1, gyro_noise_std_rad_s: 0.006},
              mocap: {position_noise_std_m: 0.002, attitude_noise_std_rad: 0.003}}

open_world:                               # physics and faults the vocabulary has no word for: never "clean", and no
                                          # implausible finding (sim/diagnosis/generate.py open_world_cases)
  - name: reaction_torque_low_rotor1
    description: rotor 1's reaction torque 20 % below the others' (another propeller type on one arm)
    torque_scale: {1: 0.8}
  - name: intermittent_rotor2
    description: rotor 2 loses 35 % of its thrust for 0.3 s every 4 s (a loose connector)
    rotor_fault: {rotor: 2, gain: 0.65, every_s: 4.0, length_s: 0.3}
  - name: stale_imu_rows
    description: 10 % of the log rows repeat the IMU values of the row before (a link that drops IMU packets)
    stale_imu_fraction: 0.10
  # physics the vocabulary lacks, flown by the simulator's own models (sim/dynamics.py, sim/sensors.py), which are
  # not the discovery stage's linear features: flapping damping ~ thrust x rate, each rotor's H-force at its hub,
  # a discrete IIR filter on the IMU.  `truth` is what the discovery must name (tests/test_discovery.py).
  - name: rate_damping
    description: rotor flapping damps every body rate, a moment -k T omega (0.08 N m s/rad on roll and pitch, 0.04 on yaw at hover)
    aero: {flap_damping_nms_per_rad_per_n: [0.00583, 0.00583, 0.00291]}
    truth: {rate_damping_nms_per_rad: [0.08, 0.08, 0.04]}
  - name: imu_lowpass
    description: the gyro and the accelerometer behind a 12 ms first-order low-pass (the IMU's onboard filter)
    sensors: {imu: {gyro_lowpass_s: 0.012, accel_lowpass_s: 0.012}}
    truth: {gyro_lag_s: 0.012, accel_lag_s: 0.012}
  - name: intermittent_rotor3
    description: rotor 3 loses 30 % of its thrust for 0.4 s every 7 s (a motor that cuts out)
    rotor_fault: {rotor: 3, gain: 0.70, every_s: 7.0, length_s: 0.4}
    truth: {rotor: 3, loss: 0.30, length_s: 0.4, every_s: 7.0}
  - name: rotor_drag
    description: each rotor's H-force against its hub's in-plane velocity, -k F_i v_hub (0.3 N per m/s at hover)
    aero: {hub_drag_per_m_s: 0.0219}
    truth: {rotor_drag_per_m_s: 0.0219}
  - name: rate_damping_and_gain
    description: the rate damping beside a vocabulary effect, rotor 3 giving 7 % less thrust
    aero: {flap_damping_nms_per_rad_per_n: [0.00583, 0.00583, 0.00291]}
    effects: {motor_gain_mismatch: {d1: 0.0, d2: 0.0, d3: -0.07, d4: 0.0}}
    truth: {rate_damping_nms_per_rad: [0.08, 0.08, 0.04], d3: -0.07}

clean_variety:                            # clean flights the discovery stage must leave clean (tests/test_discovery.py)
  missions: [proof, scenario1, scenario3, hover]
  noise_factors: [1.0, 2.0, 0.5]
  count: 20
