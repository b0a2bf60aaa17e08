# Quanser Qball-X4, Table 4 of the thesis (from the Quanser manual); see shared/spec/model.md.
name: qball_x4
mass_kg: 1.4
jxx_kgm2: 0.03
jyy_kgm2: 0.03
jzz_kgm2: 0.04
arm_length_m: 0.2
gravity_m_s2: 9.81
pwm_min: 0.05            # 1 ms of a 20 ms period: idle
pwm_max: 0.10            # 2 ms: full
rotor_plane_height_m: 0.10   # diagnosis.md ground effect: h = z + 0.10 m
radius_m: 0.3            # cage radius used for obstacle clearance (idvd.md)
max_tilt_deg: 5.0        # attitude limit of the thesis' missions
motors:                  # rotor 1 rear, 2 front, 3 left, 4 right
  - {thrust_gain_n: 120.0, bandwidth_rad_s: 15.0, torque_gain_nm: 4.0}
  - {thrust_gain_n: 120.0, bandwidth_rad_s: 15.0, torque_gain_nm: 4.0}
  - {thrust_gain_n: 120.0, bandwidth_rad_s: 15.0, torque_gain_nm: 4.0}
  - {thrust_gain_n: 120.0, bandwidth_rad_s: 15.0, torque_gain_nm: 4.0}
