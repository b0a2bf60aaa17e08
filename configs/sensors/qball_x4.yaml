# Onboard sensors and Optitrack, model.md section "Sensors" (thesis section VI.B, appendix A).
noise: true
imu:
  accel_lsb_m_s2: 0.0326561445   # 3.33 mg/LSB * 9.80665
  accel_noise_std_m_s2: 0.05
  accel_bias_m_s2: [0.0, 0.0, 0.0]
  gyro_lsb_rad_s: 0.000218166    # 0.0125 deg/s/LSB
  gyro_range_rad_s: 1.308997     # +-75 deg/s
  gyro_noise_std_rad_s: 0.003
  gyro_bias_rad_s: [0.0, 0.0, 0.0]
magnetometer:
  heading_noise_std_rad: 0.01
  heading_bias_rad: 0.0
sonar:
  resolution_m: 0.01
  min_range_m: 0.15
  max_range_m: 6.0
  noise_std_m: 0.003
  noise_growth_per_m: 0.01
  mount_offset_m: 0.0
mocap:
  rate_hz: 100.0
  latency_s: 0.010
  position_noise_std_m: 0.0005   # Optitrack V100:R2, 10 cameras at 3-5 m (sub-mm static jitter)
  attitude_noise_std_rad: 0.001
  height_scale: 1.0
  height_offset_m: 0.0
  dropout_rate_hz: 0.0
  dropout_duration_s: 0.1
battery:
  noise_std_v: 0.01
