# A small campaign of every kind of design (20 flights, 20 s hovers, each flown and diagnosed): what
# `qball campaign configs/campaigns/smoke.yaml --out DIR` runs in about a minute on two cores.
name: smoke
description: clean hovers, a weak rotor at three sizes, sensor noise and battery state, position gains
action: fly_and_diagnose
missions: [hover]
groups:
  - name: clean                    # sensor noise only: the diagnosis should name nothing
    fixed: {duration_s: 20}
    replicates: 4
  - name: weak_rotor               # rotor 3 at 0.5, 1 and 1.5 times the proof case's 7 % thrust loss
    fixed: {duration_s: 20, seed: 10}
    vary:
      effect_size.motor_gain_mismatch: {values: [0.5, 1.0, 1.5]}
    replicates: 2
  - name: noise_and_battery        # a heavier vehicle under noisier accelerometers and part-used packs
    fixed: {duration_s: 20, seed: 20, effect_size.mass_error: 1.0}
    vary:
      sim.sensors.imu.accel_noise_std_m_s2: {range: [0.02, 0.15]}
      battery_start_v: {range: [11.0, 12.6]}
    design: {kind: latin_hypercube, samples: 6, seed: 1}
  - name: position_gains           # the Quanser outer loop's kp and kd around Table 8's 0.80 and 0.69
    fixed: {duration_s: 20, seed: 30}
    vary:
      gains.position.kp: {range: [0.5, 1.1]}
      gains.position.kd: {range: [0.4, 1.0]}
    design: {kind: sobol, samples: 4, seed: 2}
