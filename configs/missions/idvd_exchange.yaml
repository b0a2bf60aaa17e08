# Two Qballs exchanging places around an obstacle at the centre (the thesis'
# Fig. 39 scenario, here at 1 m height inside the lab box): qball_a flies from
# (-1.5, 0.6, 1) to (1.5, -0.6, 1) and qball_b the reverse, both at rest at the
# ends, around a sphere at the origin.  Both straight lines cross the sphere and
# each other, so the planner must detour and keep the vehicles apart: qball_a is
# planned first, qball_b then treats qball_a's 200 Hz reference as a moving
# obstacle with min_separation_m between the centres at every time.
# World frame W: x North, y West, z Up.
kind: idvd
name: idvd_exchange
description: Two Qballs exchange places around a spherical obstacle, with a separation constraint
desired_time_s: 25.0
arrival_tolerance_s: 0.5
hover_before_s: 20.0
sample_rate_hz: 200.0
vehicle_radius_m: null        # the vehicle config's radius_m (0.3 m)
clearance_margin_m: 0.1
bounds:
  x_m: [-3.0, 3.0]
  y_m: [-2.0, 2.0]
  z_m: [0.0, 2.0]
limits:
  max_tilt_deg: 5.0
  thrust_min_fraction: 0.1
  thrust_max_fraction: 1.0
obstacles:
  - {type: sphere, center_m: [0.0, 0.0, 1.0], radius_m: 0.3}
min_separation_m: 1.0         # two cage radii (0.6 m) plus 0.4 m for tracking errors
vehicles:
  - name: qball_a
    start: {position_m: [-1.5, 0.6, 1.0]}
    goal:  {position_m: [1.5, -0.6, 1.0]}
  - name: qball_b
    start: {position_m: [1.5, -0.6, 1.0]}
    goal:  {position_m: [-1.5, 0.6, 1.0]}
planner:
  nodes_search: 40            # tau nodes during the search (coarse, with search_margins)
  nodes_verify: 200           # the thesis' N for the final cost; the 200 Hz samples are checked too
  max_starts: 4               # Nelder-Mead runs at most (best guess, best on the other side, ...)
  stop_when_feasible: true
  max_evaluations: 600        # per run
  xatol: 0.3                  # in units of simplex_step (loose, like the thesis TolX = 0.1)
  fatol: 0.01                 # cost units (the thesis: TolFun = 0.1)
  # initial simplex edges of the internal parameters: lambda''(0), lambda''(1) (per s^2),
  # start jerk (per m, s units), its angle (rad), goal jerk, its angle, arrival/T_des
  simplex_step: [2.0, 2.0, 10.0, 0.1, 10.0, 0.1, 0.01]
  simplex_step_snap: [200.0, 0.2]   # snap magnitude (per m, s units) and angle, ends with a given jerk (re-planning)
  simplex_step_lambda0: 0.3         # log of the start speed-factor scale (re-planning)
  min_speed_factor: 0.05
  weights: {time: 10.0, effort: 0.01, clearance: 10.0, attitude: 1.0, thrust: 1.0, bounds: 1.0, speed_factor: 10.0, separation: 10.0}
  scales: {time_s: 1.0, clearance_m: 0.01, attitude_deg: 0.1, thrust_n: 0.1, bounds_m: 0.01, speed_factor: 0.01, separation_m: 0.01}
  search_margins: {clearance_m: 0.01, attitude_deg: 0.05, thrust_n: 0.05, bounds_m: 0.005, separation_m: 0.01}
  initial_guess:
    lambda_d2: [0.0, 6.0]
    lateral_offset_m: [0.0, 0.6, 1.0, 1.4]
    forward_jerk: [0.0, 60.0]
    snap_per_m: [500.0, 2000.0]       # tried sideways when an end's jerk is given
    thesis_guess: true
