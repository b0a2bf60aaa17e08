# The diagnosis' detection limits (docs/experiments/campaigns.md): every effect of the vocabulary (sim/effects/) hidden
# alone in a hover of 15, 30 or 60 s at 1/16 .. 1 times its proof case's size (the size the concealed-flight
# generator hides it at), 8 seeds each, and 330 clean hovers for the false-alarm rate: 2,010 flights, each
# flown and diagnosed against the nominal Qball-X4.
#   qball campaign configs/campaigns/detection_limits.yaml --out runs/detection_limits
name: detection_limits
description: P(the diagnosis names the hidden effect) against its size and the hover's length; false alarms
action: fly_and_diagnose
missions: [hover]
groups:
  - name: clean                      # sensor noise only: any finding is a false alarm
    fixed: {seed: 1000}
    vary:
      duration_s: {values: [15, 30, 60]}
    replicates: 110
  - name: ground_effect
    vary:
      effect_size.ground_effect: {values: [0.0625, 0.125, 0.25, 0.5, 1.0]}
      duration_s: {values: [15, 30, 60]}
    replicates: 8
  - name: body_drag
    vary:
      effect_size.body_drag: {values: [0.0625, 0.125, 0.25, 0.5, 1.0]}
      duration_s: {values: [15, 30, 60]}
    replicates: 8
  - name: wind
    vary:
      effect_size.wind: {values: [0.0625, 0.125, 0.25, 0.5, 1.0]}
      duration_s: {values: [15, 30, 60]}
    replicates: 8
  - name: mass_error
    vary:
      effect_size.mass_error: {values: [0.0625, 0.125, 0.25, 0.5, 1.0]}
      duration_s: {values: [15, 30, 60]}
    replicates: 8
  - name: motor_gain_mismatch
    vary:
      effect_size.motor_gain_mismatch: {values: [0.0625, 0.125, 0.25, 0.5, 1.0]}
      duration_s: {values: [15, 30, 60]}
    replicates: 8
  - name: motor_lag_mismatch
    vary:
      effect_size.motor_lag_mismatch: {values: [0.0625, 0.125, 0.25, 0.5, 1.0]}
      duration_s: {values: [15, 30, 60]}
    replicates: 8
  - name: battery_sag
    vary:
      effect_size.battery_sag: {values: [0.0625, 0.125, 0.25, 0.5, 1.0]}
      duration_s: {values: [15, 30, 60]}
    replicates: 8
  - name: cg_offset
    vary:
      effect_size.cg_offset: {values: [0.0625, 0.125, 0.25, 0.5, 1.0]}
      duration_s: {values: [15, 30, 60]}
    replicates: 8
  - name: inertia_error
    vary:
      effect_size.inertia_error: {values: [0.0625, 0.125, 0.25, 0.5, 1.0]}
      duration_s: {values: [15, 30, 60]}
    replicates: 8
  - name: idle_offset
    vary:
      effect_size.idle_offset: {values: [0.0625, 0.125, 0.25, 0.5, 1.0]}
      duration_s: {values: [15, 30, 60]}
    replicates: 8
  - name: mocap_latency
    vary:
      effect_size.mocap_latency: {values: [0.0625, 0.125, 0.25, 0.5, 1.0]}
      duration_s: {values: [15, 30, 60]}
    replicates: 8
  - name: mocap_height_scale
    vary:
      effect_size.mocap_height_scale: {values: [0.0625, 0.125, 0.25, 0.5, 1.0]}
      duration_s: {values: [15, 30, 60]}
    replicates: 8
  - name: gyro_bias
    vary:
      effect_size.gyro_bias: {values: [0.0625, 0.125, 0.25, 0.5, 1.0]}
      duration_s: {values: [15, 30, 60]}
    replicates: 8
  - name: accel_bias
    vary:
      effect_size.accel_bias: {values: [0.0625, 0.125, 0.25, 0.5, 1.0]}
      duration_s: {values: [15, 30, 60]}
    replicates: 8
