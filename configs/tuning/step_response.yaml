# Step and frequency response of each axis from a recording (sim/analysis/step_response.py): set point -> measured
# motion over the airborne rows: Welch spectra (frequency response, coherence) and a ridge deconvolution (step).
rate_hz: 50.0                  # resampled to this (the loops' motion is below 10 Hz; the recordings are 200 Hz)
regularization: 0.01           # ridge term, a fraction of the set-point increments' energy
axes:
  x:     {setpoint: cmd_x, measured: [mocap_x], window_s: 20.0, horizon_s: 10.0, min_setpoint_std: 0.05, loop: "position loop x"}
  y:     {setpoint: cmd_y, measured: [mocap_y], window_s: 20.0, horizon_s: 10.0, min_setpoint_std: 0.05, loop: "position loop y"}
  z:     {setpoint: cmd_z_sigmoid, measured: [sonar, mocap_z], window_s: 20.0, horizon_s: 10.0, min_setpoint_std: 0.05, loop: "height loop (in flight)"}
  roll:  {setpoint: cmd_roll, measured: [mocap_roll, est_roll], window_s: 4.0, horizon_s: 1.5, min_setpoint_std: 0.005, loop: "roll loop"}
  pitch: {setpoint: cmd_pitch, measured: [mocap_pitch, est_pitch], window_s: 4.0, horizon_s: 1.5, min_setpoint_std: 0.005, loop: "pitch loop"}
