name: hover
kind: waypoints
description: Take off to 0.5 m and hover over the origin (`qball sim hover --duration N` sets the length).
throttle_up_s: 1.0
duration_s: 20.0
land_at_end: false   # hover until the operator lands (the station's land-at-mission-end does not apply)
waypoints:
  - {x_m: 0.0, y_m: 0.0, height_m: 0.5, heading_deg: 0.0, wait_s: 0.0}
