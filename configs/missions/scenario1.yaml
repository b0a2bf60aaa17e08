name: scenario1
kind: waypoints
description: >
  Thesis flight test 1 (chapter VI): hover at 0.5 m, then an inverted-L ground track,
  1 m along the Optitrack z axis (South, i.e. -x in W) and then 1 m along its x axis (East, -y in W).
throttle_up_s: 1.0
duration_s: 55.0
waypoints:
  - {x_m: 0.0, y_m: 0.0, height_m: 0.5, wait_s: 10.0}
  - {x_m: -1.0, y_m: 0.0, height_m: 0.5, wait_s: 12.0}
  - {x_m: -1.0, y_m: -1.0, height_m: 0.5, wait_s: 12.0}
