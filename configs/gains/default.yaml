# Flight controller gains and limits. Table 8 of the thesis (docs/spec/gnc.md) where it gives them;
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
  # Bryson: 1/(0.05 rad)^2, 1/(0.5 rad/s)^2, -, 1/(0.2 rad s)^2.  A stronger integral (900, pole at -1.5 rad/s)
  # sits under the outer loop (2.8 rad/s) and, once a 1 m leg saturates the 5 deg tilt limit, locks into a
  # +-5 deg, 0.8 Hz limit cycle that never decays (measured: pitch std 3.5 deg in hover after scenario 1).
  q: [400.0, 4.0, 0.0, 25.0]
  r: 10000.0                 # 1/(0.01 duty)^2
estimator:
  cf_time_constant_s: 2.0    # complementary filter: accelerometer weight 1/tau
  velocity_filter_rad_s: 20.0  # position derivative through 20 s/(s+20), as in the thesis' logs
  sonar_filter_rad_s: 10.0   # 1 cm sonar steps differentiated at 20 rad/s are 0.2 m/s spikes
trajectory:                  # guidance source 1: following a planned trajectory (IDVD, gnc.md eq. 73-74)
  follower: pid              # pid: Cichella-style follower over the inner loops above (`controller`) |
                             # so3: Lee 2010 geometric controller, replaces position, attitude and height loops
  # Tuned on the thesis' mission (idvd_obstacle) with nominal sensor noise, seeds 0 and 1 (docs/experiments/idvd.md);
  # both followers stay stable at twice these position gains.
  pid:                       # a_cmd = a_ref + kp (p_ref - p) + kd (v_ref - v) + ki int, tilt from flatness (eq. 50)
    kp: 4.0                  # (m/s^2) per m: 2 rad/s, a third of the LQR inner loop's bandwidth
    kd: 2.8                  # (m/s^2) per m/s: damping ratio 0.7 with kp
    ki: 0.2                  # (m/s^2) per m s: removes a steady offset (e.g. an attitude-estimate bias)
    integrator_limit_m_s2: 0.1   # about 0.6 deg of tilt
  so3:                       # Lee, Leok, McClamroch 2010 on the onboard estimates; gains in SI units
    kx: 5.6                  # N per m: m w^2 with w = 2 rad/s (1.4 kg)
    kv: 4.0                  # N per m/s: 2 zeta w m, zeta 0.71 (5 N per m/s and more excites the attitude loop)
    ki: 0.5                  # N per m s: integral of the position error (not in Lee 2010)
    integrator_limit_n: 0.3  # N per axis (about 1.3 deg of tilt, 2 % of the hover thrust)
    # attitude loop with the lead below: s^3 + w_f s^2 + w_f kW/J s + w_f kR/J, poles -6.6 +- 6.8j and -32 rad/s
    # roll/pitch (J = 0.03 kg m^2); without the lead the same gains ring (zeta 0.3, the motor lag at 15 rad/s)
    kr: [1.9, 1.9, 0.36]     # N m per rad: roll, pitch, yaw (Jzz 0.04 kg m^2: about 3 rad/s)
    kw: [0.34, 0.34, 0.22]   # N m per rad/s
    height_source: sonar     # sonar | optitrack: the thesis flies height on the sonar (Optitrack z is biased mid-air)
    motor_lead_rad_s: 45.0   # lead (s/15 + 1)/(s/45 + 1) on each channel: the motor lag pole moves to 45 rad/s (0: off)
  replan:                    # update switch (thesis Fig. 62): re-plan from the current state when off the reference
    enabled: true
    threshold_m: 0.15        # position discrepancy that triggers a re-plan, m
    check_period_s: 0.1      # tested every 20 ticks
    min_interval_s: 2.0      # at most one re-plan per 2 s (the follower needs time to act on the new plan)
    max_replans: 5           # per manoeuvre
