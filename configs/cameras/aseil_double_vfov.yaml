# What-if (beyond the thesis): two cameras at each ASEIL location, split up/down
# instead of left/right.  Each pair starts from the original aim at (0, 0, 1)
# and is then tilted about the camera's own image-horizontal axis by +/- vfov/2
# = +/- 15 deg, so the two images meet edge to edge at the original optical axis
# and together span 46 x 60 deg: the vertical FOV, which limits coverage near
# the camera plane, is doubled.  20 cameras.
# Room, zone, sensor and aim point come from aseil.yaml.
description: ASEIL what-if, 20 cameras, two per location tilted +/- vfov/2 (doubled vertical FOV)
extends: aseil.yaml
cameras:
  - {name: "1U", position_m: [-4.853995, 5.6198, 3.395093], tilt_offset_deg: 15.0}
  - {name: "1D", position_m: [-4.853995, 5.6198, 3.395093], tilt_offset_deg: -15.0}
  - {name: "2U", position_m: [-4.173877, 3.953969, 3.38346], tilt_offset_deg: 15.0}
  - {name: "2D", position_m: [-4.173877, 3.953969, 3.38346], tilt_offset_deg: -15.0}
  - {name: "3U", position_m: [-4.773333, 2.28821, 3.340947], tilt_offset_deg: 15.0}
  - {name: "3D", position_m: [-4.773333, 2.28821, 3.340947], tilt_offset_deg: -15.0}
  - {name: "4U", position_m: [-4.853995, -1.311777, 3.318943], tilt_offset_deg: 15.0}
  - {name: "4D", position_m: [-4.853995, -1.311777, 3.318943], tilt_offset_deg: -15.0}
  - {name: "5U", position_m: [-4.798242, 0.675607, 3.327053], tilt_offset_deg: 15.0}
  - {name: "5D", position_m: [-4.798242, 0.675607, 3.327053], tilt_offset_deg: -15.0}
  - {name: "6U", position_m: [-1.127673, -1.624753, 3.596775], tilt_offset_deg: 15.0}
  - {name: "6D", position_m: [-1.127673, -1.624753, 3.596775], tilt_offset_deg: -15.0}
  - {name: "7U", position_m: [2.396973, -1.74993, 3.660483], tilt_offset_deg: 15.0}
  - {name: "7D", position_m: [2.396973, -1.74993, 3.660483], tilt_offset_deg: -15.0}
  - {name: "8U", position_m: [2.3911163, 0.704523, 3.656286], tilt_offset_deg: 15.0}
  - {name: "8D", position_m: [2.3911163, 0.704523, 3.656286], tilt_offset_deg: -15.0}
  - {name: "9U", position_m: [2.410183, 2.483713, 3.707655], tilt_offset_deg: 15.0}
  - {name: "9D", position_m: [2.410183, 2.483713, 3.707655], tilt_offset_deg: -15.0}
  - {name: "10U", position_m: [2.184218, 5.220389, 3.7], tilt_offset_deg: 15.0}
  - {name: "10D", position_m: [2.184218, 5.220389, 3.7], tilt_offset_deg: -15.0}
