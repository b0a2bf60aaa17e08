# Longer hovers must never detect less (issue 26 item 9): the two effects the full campaign
# (detection_limits.yaml, 2,010 flights) named less often in 60 s hovers than in 15 and 30 s ones, at their
# proof size, and clean 60 s hovers for false alarms: 42 flights.
#   qball campaign configs/campaigns/detection_limits_long.yaml --out runs/detection_limits_long
name: detection_limits_long
description: P(named) of mocap height scale and body drag against the hover's length, and clean long hovers
action: fly_and_diagnose
missions: [hover]
groups:
  - name: clean
    fixed: {seed: 1000, duration_s: 60}
    replicates: 6
  - name: mocap_height_scale
    vary:
      effect_size.mocap_height_scale: {values: [1.0]}
      duration_s: {values: [15, 30, 60]}
    replicates: 6
  - name: body_drag
    vary:
      effect_size.body_drag: {values: [1.0]}
      duration_s: {values: [15, 30, 60]}
    replicates: 6
