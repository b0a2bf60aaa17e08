# Crazyflie 2.1 gains (configs/vehicle/crazyflie21.yaml), derived from the Qball-X4's (default.yaml) so that
# every loop has the same closed-loop dynamics on the smaller vehicle: a gain in command units is the Qball's
# times S = (inertia / channel gain)_CF / (inertia / channel gain)_Qball on its axis (sim/airframe.py
# channel_gain at hover; the Crazyflie's thrust slope there is 2.59e-6 N per count):
#   height (mass / collective gain): S_z = (0.027 / 1.036e-5) / (1.4 / 480)        = 893,497 counts per duty
#   roll, pitch (J / moment gain):   S_r = (1.657e-5 / 3.367e-7) / (0.03 / 48)     =  78,744
#   yaw (J_zz / yaw gain):           S_y = (2.926e-5 / 6.180e-8) / (0.04 / 16)     = 189,407
# and the LQR's r is 10000 / S_r^2, so its poles are the Qball's.  Gains in SI units (position, followers'
# accelerations) are the Qball's; the SO(3) follower's forces and moments scale with mass and inertia.
controller: quanser          # quanser (default Quanser structure) | pid (the thesis' proposed cascade)
limits:
  climit: 4000.0             # roll/pitch increment limit, counts: twice the Qball's 0.025 x S_r (the Crazyflie has more authority)
  vlimit: 0.3                # horizontal velocity limit, m/s (Table 8)
  vlimith: 0.1               # height velocity limit, m/s (Table 8); applied only when limit_height_rate
  limit_height_rate: false   # the thesis' 0.7 s height rise cannot come from a 0.1 m/s limit on 0.5 m: off by default
  tlimit: 0.2618             # roll/pitch command limit, rad (15 deg; the vehicle file allows 20)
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
  inner_kp: 3834.9           # counts per rad (0.0487 x S_r)
  inner_ki: 3149.8           # counts per rad s
  inner_kd: 728.39           # counts per rad/s
  inner_integrator_limit: 393.72  # counts
heading:                     # Table 8 heading channel: PD with yaw damper, on the Optitrack yaw
  kp: 5985.3                 # counts per rad (0.0316 x S_y)
  kd: 2841.1                 # counts per rad/s
  limit: 3788.1              # counts
height:                      # Table 8 height channel: PID on the sonar
  kp: 5539.7                 # counts per m (0.0062 x S_z)
  ki: 2859.2                 # counts per m s, in flight
  kd: 5361.0                 # counts per m/s
  ki_takeoff: 2859.2         # gain scheduling: integrator gain during take-off
  ki_landing: 1429.6         # and during landing (half)
  integrator_limit: 3574.0   # counts
  sigmoid_time_s: 2.0        # sigmoid command modifier: duration of a height step
  hover_feedforward: true    # the hover command from the thrust curve: 36,556 counts at 27 g
inner_lqr:                   # LQR on the roll/pitch model of model.md, x = [angle error, rate, actuator, integral]
  # Bryson: 1/(0.05 rad)^2, 1/(0.5 rad/s)^2, -, 1/(0.2 rad s)^2.  A stronger integral (900, pole at -1.5 rad/s)
  # sits under the outer loop (2.8 rad/s) and, once a 1 m leg saturates the 5 deg tilt limit, locks into a
  # +-5 deg, 0.8 Hz limit cycle that never decays (measured: pitch std 3.5 deg in hover after scenario 1).
  q: [400.0, 4.0, 0.0, 25.0]
  r: 1.6127e-6               # 10000 / S_r^2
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
    kx: 0.108                # N per m: m w^2 with w = 2 rad/s (0.027 kg)
    kv: 0.0771               # N per m/s: the Qball's 4.0 x 0.027 / 1.4
    ki: 0.00964              # N per m s: the Qball's 0.5 x 0.027 / 1.4
    integrator_limit_n: 0.00579  # N per axis (the Qball's x 0.027 / 1.4)
    # attitude loop with the lead below: s^3 + w_f s^2 + w_f kW/J s + w_f kR/J, poles -6.6 +- 6.8j and -32 rad/s
    # roll/pitch (J = 0.03 kg m^2); without the lead the same gains ring (zeta 0.3, the motor lag at 15 rad/s)
    kr: [1.0496e-3, 1.0549e-3, 2.6334e-4]   # N m per rad: the Qball's x J_CF / J_Qball per axis
    kw: [1.8782e-4, 1.8877e-4, 1.6094e-4]   # N m per rad/s
    height_source: optitrack # no sonar on a Crazyflie
    motor_lead_rad_s: 45.0   # lead (s/15 + 1)/(s/45 + 1) on each channel: the motor lag pole moves to 45 rad/s (0: off)
  replan:                    # update switch (thesis Fig. 62): re-plan from the current state when off the reference
    enabled: true
    threshold_m: 0.15        # position discrepancy that triggers a re-plan, m
    check_period_s: 0.1      # tested every 20 ticks
    min_interval_s: 2.0      # at most one re-plan per 2 s (the follower needs time to act on the new plan)
    max_replans: 5           # per manoeuvre
