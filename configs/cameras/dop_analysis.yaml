# Settings of the motion-capture DOP analysis (sim/dop, `qball dop`).  Not a
# camera file: camera files are aseil*.yaml.  Frame W (x North, y West, z Up), m.
min_cameras:
  pseudorange: 3          # thesis: at least 3 cameras or the point is not tracked
  bearing: 2              # two bearings fix a point
map:
  grid_points: 200        # per axis, over the whole room floor plan
  zone_spacing_m: 0.05    # statistics grid over the flyable zone (71 x 51 points)
  heights_m: [0.5, 1.2, 1.8, 2.5]     # thesis Fig. 36
  extra_heights_m: [-1.0, -2.0]       # thesis Fig. 37: "as if the ceiling were 1-2 m higher"
  singular_rcond: 1.0e-9  # det(H^T H)/(tr/3)^3 below this: geometry singular, point untracked
exchange:                 # thesis Fig. 39; see sim/dop/exchange.py
  start_a_m: [-1.2, -0.9, 0.0]   # on the floor, opposite corners of the flyable zone,
  start_b_m: [1.2, 0.9, 0.0]     # symmetric about the obstacle at the origin
  peak_height_m: 2.8      # thesis: "flying almost up to the ceiling, 2.8 m"
  lateral_offset_m: 0.6   # A and B pass 1.2 m apart at mid-path
  obstacle_centre_m: [0.0, 0.0, 1.0]
  obstacle_radius_m: 0.5
  vehicle_radius_m: 0.3   # idvd.md: Qball radius 0.3 m
  duration_s: 20.0
  rate_hz: 50.0
figures:
  dpi: 110
  dop_levels: [0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0, 5.0, 10.0, 20.0]
  sigma_levels_mm: [1.0, 2.0, 3.0, 5.0, 10.0, 20.0, 50.0]
placement:
  # Objective: primary the fraction of these samples seen by >= min_cameras
  # (and not singular), secondary the pdop_percentile-th PDOP over them.
  sample_heights_m: [0.3, 0.8, 1.3, 1.8, 2.3, 2.8]   # the whole flight envelope of the exchange (up to 2.8 m)
  sample_spacing_m: 0.15
  min_cameras: 3
  pdop_percentile: 100    # 100 = the worst PDOP (95 lets a few samples blow up, see docs/experiments/dop.md)
  mounts:
    wall_spacing_m: 0.5
    wall_heights_m: [3.6]   # just under the 3.7 m mounting limit: "mount them high"
    wall_inset_m: 0.05
    corner_clearance_m: 0.1
    ceiling_spacing_m: 1.0  # 0 disables ceiling mounts
    ceiling_drop_m: 0.05
  aims:
    grid: [3, 3]            # aim points at the centres of a 3 x 3 split of the zone
    heights_m: [1.0]
  refine:
    exchange_sweeps: 3      # then the pattern search below
    yaw_step_deg: 8.0
    pitch_step_deg: 6.0
    min_step_deg: 1.0
    neighbour_radius_m: 1.05  # up to two wall steps (0.5 m) or one ceiling step (1 m) either way
    max_sweeps: 30
    max_evaluations: 8000
  seed: 20130601
  max_seconds: 45.0
