# The thesis' IDVD mission (chapter VIII, appendix C): fly from (-1.5, 0, 1) to
# (1.5, 0, 1) m, at rest at both ends, around a 0.5 x 0.5 x 2 m box at the origin.
# The script models the box as a vertical cylinder of radius 0.4 m (the box's
# half-diagonal is 0.35 m) and uses a safe radius rsafe = 0.8 m, which it
# explains as "r obstacle 0.4 + Qball radius 0.3" (= 0.7): the extra 0.1 m is
# kept here as an explicit clearance margin, so 0.4 + 0.3 + 0.1 = 0.8 m.
# World frame W: x North, y West, z Up.
kind: idvd
name: idvd_obstacle
description: Thesis obstacle-avoidance mission, hover-to-hover around a box at the origin
desired_time_s: 30.0          # T_des
arrival_tolerance_s: 0.5      # |t_f - T_des| accepted as on time
hover_before_s: 20.0          # the thesis hovers 20 s at the start before the manoeuvre
sample_rate_hz: 200.0         # the controller rate
vehicle_radius_m: null        # null: the vehicle config's radius_m (0.3 m)
clearance_margin_m: 0.1       # beyond the vehicle radius: r_safe = 0.4 + 0.3 + 0.1 = 0.8 m (the script's rsafe)
bounds:                       # lab drawing (the Optitrack flyable zone is smaller: x -1.5..2, y -1.5..1)
  x_m: [-3.0, 3.0]
  y_m: [-2.0, 2.0]
  z_m: [0.0, 2.0]
limits:
  max_tilt_deg: 5.0           # the thesis' attitude limit (attlimit)
  thrust_min_fraction: 0.1    # keep clear of free fall (the flatness map is singular at a_z = -g)
  thrust_max_fraction: 1.0    # of 4 K (pwm_max - pwm_min) = 24 N
obstacles:
  - {type: cylinder, center_m: [0.0, 0.0], radius_m: 0.4, z_range_m: [0.0, 2.0]}
vehicles:
  - name: qball_a
    heading_deg: 0.0
    start: {position_m: [-1.5, 0.0, 1.0], velocity_m_s: [0, 0, 0], acceleration_m_s2: [0, 0, 0]}   # jerk free (varied)
    goal:  {position_m: [1.5, 0.0, 1.0], velocity_m_s: [0, 0, 0], acceleration_m_s2: [0, 0, 0]}
planner: &planner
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
