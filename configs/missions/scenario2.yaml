name: scenario2
kind: waypoints
description: >
  Thesis flight test 2: height steps 0.5 -> 1.0 -> 1.5 -> 1.0 -> 0.5 m, then land.  The Optitrack
  height error the thesis measured (0.26 m at 0.5 m ... 0.52 m at 1.5 m, gnc.md) is switched on:
  mocap_z = 1.26 z + 0.13 m fits those numbers; the sonar flies the height.
throttle_up_s: 1.0
duration_s: 120.0
land_at_end: true
waypoints:
  - {x_m: 0.0, y_m: 0.0, height_m: 0.5, wait_s: 15.0}
  - {x_m: 0.0, y_m: 0.0, height_m: 1.0, wait_s: 15.0}
  - {x_m: 0.0, y_m: 0.0, height_m: 1.5, wait_s: 15.0}
  - {x_m: 0.0, y_m: 0.0, height_m: 1.0, wait_s: 15.0}
  - {x_m: 0.0, y_m: 0.0, height_m: 0.5, wait_s: 15.0}
sim_overrides:
  sensors: {mocap: {height_scale: 1.26, height_offset_m: 0.13}}
