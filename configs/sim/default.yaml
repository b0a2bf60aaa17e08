# The nominal simulated Qball-X4: no hidden physics, thesis sensors.
vehicle: {include: ../vehicle/qball_x4.yaml}
battery: {include: ../vehicle/battery.yaml}
sensors: {include: ../sensors/qball_x4.yaml}
settings:
  dt_s: 0.005        # 200 Hz, the onboard control rate
  integrator: rk4    # euler reproduces the thesis' Simulink ode1
  kinematics: quaternion
