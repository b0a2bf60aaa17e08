# Waypoint state machine (gnc.md, Fig. 16-17) and the operator's safety rules around it.
init_time_s: 3.0            # state 0 -> 1 needs time > 3 s ...
throttle_threshold: 0.1     # ... and joystick throttle > 0.1; throttle back below it lands
takeoff_tolerance_m: 0.1    # state 1 -> 2: height within 0.1 m ...
takeoff_hold_s: 1.0         # ... for 1 s (gnc.md choice)
position_tolerance_m: 0.1   # state 2 -> 3: position error < 0.1 m
mocap_timeout_s: 0.5        # Optitrack lost this long -> land
landed_height_m: 0.18       # sonar at or below this (its minimum range is 0.15 m) ...
landed_hold_s: 1.0          # ... for this long -> landed, motors stop
x_limits_m: [-2.0, 2.0]     # command limits (Fig. 16, 68)
y_limits_m: [-2.0, 2.0]
height_limits_m: [0.0, 2.0]
heading_limit_deg: 170.0
command_rate_limit_m_s: 10.0
heading_rate_limit_deg_s: 30.0   # heading command slew (choice: keeps the yaw rate inside the gyro's 75 deg/s range)
