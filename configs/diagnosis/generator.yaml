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

cases:
  - name: ground_effect
    effects: {ground_effect: {radius_m: 0.18}}
    tolerance: {radius_m: 0.02}
  - name: body_drag
    effects: {body_drag: {kxy: 0.35, kz: 0.5}}
    tolerance: {kxy: 0.07, kz: 0.12}
  - name: wind
    effects: {wind: {fx: 0.25, fy: -0.15, gust_std_n: 0.02}}
    tolerance: {fx: 0.03, fy: 0.03}
  - name: mass_error                      # a 150 g payload
    effects: {mass_error: {mass_kg: 1.55}}
    tolerance: {mass_kg: 0.02}
  - name: motor_gain_mismatch             # rotor 3 gives 7 % less thrust
    effects: {motor_gain_mismatch: {d1: 0.0, d2: 0.0, d3: -0.07, d4: 0.0}}
    tolerance: {d1: 0.015, d2: 0.015, d3: 0.015, d4: 0.015}
  - name: motor_lag_mismatch              # a sluggish motor/ESC on rotor 2
    effects: {motor_lag_mismatch: {omega1: 15.0, omega2: 9.0, omega3: 15.0, omega4: 15.0}}
    tolerance: {omega1: 1.5, omega2: 1.5, omega3: 1.5, omega4: 1.5}
  - name: battery_sag                     # thrust ~ V^2 on a half-used pack
    effects: {battery_sag: {exponent: 2.0}}
    battery_start_v: 11.6
    tolerance: {exponent: 0.3}
  - name: cg_offset                       # battery seated 6 mm forward, 4 mm right
    effects: {cg_offset: {dx_m: 0.006, dy_m: -0.004}}
    tolerance: {dx_m: 0.001, dy_m: 0.001}
  - name: inertia_error
    effects: {inertia_error: {jxx: 0.038, jyy: 0.042, jzz: 0.055}}
    tolerance: {jxx: 0.004, jyy: 0.004, jzz: 0.008}
  - name: idle_offset                     # ESC end points 40 us late
    effects: {idle_offset: {idle: 0.052}}
    tolerance: {idle: 0.0005}
  - name: mocap_latency
    effects: {mocap_latency: {delay_s: 0.035}}
    tolerance: {delay_s: 0.005}
  - name: mocap_height_scale              # the thesis' Optitrack height error (scenario 2)
    effects: {mocap_height_scale: {scale: 1.26, offset_m: 0.13}}
    tolerance: {scale: 0.02, offset_m: 0.02}
  - name: gyro_bias
    effects: {gyro_bias: {bx: 0.012, by: -0.01, bz: 0.008}}
    tolerance: {bx: 0.002, by: 0.002, bz: 0.002}
  - name: accel_bias
    effects: {accel_bias: {bx: 0.15, by: -0.1, bz: 0.2}}
    tolerance: {bx: 0.03, by: 0.03, bz: 0.03}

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
