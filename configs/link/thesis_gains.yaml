# The thesis' layout (default.yaml) plus the onboard gains an operator tunes live, carried up the link,
# and the version the vehicle reports in force: a change made at the station is confirmed only when the
# vehicle says it flies it (backend/link/layout.py).  The onboard model must append exactly these
# fields to both Stream blocks; `qball emulate --layout` this file honours them.
extends: default.yaml
name: thesis_gains
description: >
  The thesis' layout with the live-tunable gains (position, height, heading loops and the
  velocity/tilt limits) sent to the Qball; gains_version is echoed in its telemetry.
host_to_qball:
  message_bytes: 288      # 36 doubles: the 25 of default.yaml, the version and 10 gains
  append:
    - {name: gains_version, min: 0.0, max: 1.0e9}          # counts up with each change (0: none sent)
    - {name: gain_position_kp, gain: position.kp, min: 0.0, max: 10.0, unit: rad/m}
    - {name: gain_position_ki, gain: position.ki, min: 0.0, max: 10.0, unit: rad/(m s)}
    - {name: gain_position_kd, gain: position.kd, min: 0.0, max: 10.0, unit: rad/(m/s)}
    - {name: gain_vlimit, gain: limits.vlimit, min: 0.0, max: 5.0, unit: m/s}
    - {name: gain_tlimit, gain: limits.tlimit, min: 0.0, max: 0.8, unit: rad}
    - {name: gain_height_kp, gain: height.kp, min: 0.0, max: 10.0, unit: duty/m}
    - {name: gain_height_ki, gain: height.ki, min: 0.0, max: 10.0, unit: duty/(m s)}
    - {name: gain_height_kd, gain: height.kd, min: 0.0, max: 10.0, unit: duty/(m/s)}
    - {name: gain_heading_kp, gain: heading.kp, min: 0.0, max: 10.0, unit: duty/rad}
    - {name: gain_heading_kd, gain: heading.kd, min: 0.0, max: 10.0, unit: duty/(rad/s)}
qball_to_host:
  message_bytes: 304      # 38 doubles: the 37 of default.yaml and the version in force
  append:
    - {name: gains_version, min: 0.0, max: 1.0e9}          # the change the vehicle flies (0: its own gains)
