name: scenario3
kind: waypoints
description: >
  Thesis flight test 3: hover at 0.5 m, turn to heading +120 deg (counter-clockwise), then turn
  -120 deg (clockwise) back to 0.
throttle_up_s: 1.0
duration_s: 50.0
waypoints:
  - {x_m: 0.0, y_m: 0.0, height_m: 0.5, heading_deg: 0.0, wait_s: 10.0}
  - {x_m: 0.0, y_m: 0.0, height_m: 0.5, heading_deg: 120.0, wait_s: 12.0}
  - {x_m: 0.0, y_m: 0.0, height_m: 0.5, heading_deg: 0.0, wait_s: 12.0}
