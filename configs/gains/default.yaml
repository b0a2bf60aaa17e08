# Flight controller gains and limits. Table 8 of the thesis (shared/spec/gnc.md) where it gives them;
# the rest are this project's design choices, documented beside each value.
controller: quanser          # quanser (default Quanser structure) | pid (the thesis' proposed cascade)
limits:
  climit: 0.025              # roll/pitch PWM increment limit, duty (Table 8)
  vlimit: 0.3                # horizontal velocity limit, m/s (Table 8)
  vlimith: 0.1               # height velocity limit, m/s (Table 8); applied only when limit_height_rate
  limit_height_rate: false   # the thesis' 0.7 s height rise cannot come from a 0.1 m/s limit on 0.5 m: off by default
  tlimit: 0.0873             # roll/pitch command limit, rad (5 deg, Table 8)
position:                    # Quanser outer loop, Table 8 "roll/pitch channel, outer loop"
  kp: 0.7988                 # rad per m
  ki: 0.1                    # rad per m s
  kd: 0.6901                 # rad per m/s
  integrator_limit_rad: 0.03 # anti-windup clamp of ki * integral
cascade:                     # proposed PID cascade (gnc.md): position -> velocity -> attitude
  # Table 8's kp/kd (1.16 1/s) and kd (0.69 rad per m/s) limit-cycle at about 0.7 Hz over the slower PID
  # inner loop (5 deg conical motion in hover, measured); retuned down until the hover is quiet:
  kpos: 1.0                  # (m/s) per m
  kv_p: 0.45                 # rad per m/s
  kv_i: 0.1                  # rad per m
  integrator_limit_rad: 0.03
  # inner roll/pitch PID: poles placed at -4+-12j, -6, -1 rad/s on the model of sim/control/lqr.py
  # (without actuator-state feedback the poles must sum to -omega = -15 rad/s, so the PID cannot be
  # as fast and as damped as the LQR; slower placements let the cascade limit-cycle in hover)
  inner_kp: 0.0487           # PWM duty per rad
  inner_ki: 0.04             # PWM duty per rad s
  inner_kd: 0.00925          # PWM duty per rad/s
  inner_integrator_limit: 0.005   # duty
heading:                     # Table 8 heading channel: PD with yaw damper, on the Optitrack yaw
  kp: 0.0316                 # PWM per rad
  kd: 0.015                  # PWM per rad/s
  limit: 0.02                # duty
height:                      # Table 8 height channel: PID on the sonar
  kp: 0.0062                 # PWM per m
  ki: 0.0032                 # PWM per m s, in flight
  kd: 0.006                  # PWM per m/s
  ki_takeoff: 0.0032         # gain scheduling: integrator gain during take-off (winding up on the floor overshoots)
  ki_landing: 0.0016         # and during landing (half)
  integrator_limit: 0.004    # duty
  sigmoid_time_s: 2.0        # sigmoid command modifier: duration of a height step
  hover_feedforward: true    # add m g / (4 K) = 0.0286 to u_th (gnc.md choice)
inner_lqr:                   # LQR on the roll/pitch model of model.md, x = [angle error, rate, actuator, integral]
  q: [400.0, 4.0, 0.0, 900.0]   # Bryson: 1/(0.05 rad)^2, 1/(0.5 rad/s)^2, -, 1/(0.033 rad s)^2
  r: 10000.0                 # 1/(0.01 duty)^2
estimator:
  cf_time_constant_s: 2.0    # complementary filter: accelerometer weight 1/tau
  velocity_filter_rad_s: 20.0  # position derivative through 20 s/(s+20), as in the thesis' logs
  sonar_filter_rad_s: 10.0   # 1 cm sonar steps differentiated at 20 rad/s are 0.2 m/s spikes
