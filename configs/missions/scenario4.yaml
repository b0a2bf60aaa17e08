name: scenario4
kind: waypoints
description: Thesis flight test 4, the velocity-limit sweep vlimit = 0.2 ... 0.9 m/s on the scenario 1 track.
throttle_up_s: 1.0
duration_s: 55.0
waypoints:
  - {x_m: 0.0, y_m: 0.0, height_m: 0.5, wait_s: 10.0}
  - {x_m: -1.0, y_m: 0.0, height_m: 0.5, wait_s: 12.0}
  - {x_m: -1.0, y_m: -1.0, height_m: 0.5, wait_s: 12.0}
sweep:
  vlimit: [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]
