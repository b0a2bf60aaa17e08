# What-if (thesis Fig. 45-47): two cameras at each ASEIL location, aimed to
# double the horizontal field of view.  Each pair starts from the original aim
# at (0, 0, 1) and is then panned about the camera's own image-vertical axis by
# -/+ hfov/2 = -/+ 23 deg, so the two images meet edge to edge at the original
# optical axis and together span 92 x 30 deg.  20 cameras.
# Room, zone, sensor and aim point come from aseil.yaml.
description: ASEIL what-if, 20 cameras, two per location panned -/+ hfov/2 (doubled horizontal FOV)
extends: aseil.yaml
cameras:
  - {name: "1L", position_m: [-4.853995, 5.6198, 3.395093], pan_offset_deg: -23.0}
  - {name: "1R", position_m: [-4.853995, 5.6198, 3.395093], pan_offset_deg: 23.0}
  - {name: "2L", position_m: [-4.173877, 3.953969, 3.38346], pan_offset_deg: -23.0}
  - {name: "2R", position_m: [-4.173877, 3.953969, 3.38346], pan_offset_deg: 23.0}
  - {name: "3L", position_m: [-4.773333, 2.28821, 3.340947], pan_offset_deg: -23.0}
  - {name: "3R", position_m: [-4.773333, 2.28821, 3.340947], pan_offset_deg: 23.0}
  - {name: "4L", position_m: [-4.853995, -1.311777, 3.318943], pan_offset_deg: -23.0}
  - {name: "4R", position_m: [-4.853995, -1.311777, 3.318943], pan_offset_deg: 23.0}
  - {name: "5L", position_m: [-4.798242, 0.675607, 3.327053], pan_offset_deg: -23.0}
  - {name: "5R", position_m: [-4.798242, 0.675607, 3.327053], pan_offset_deg: 23.0}
  - {name: "6L", position_m: [-1.127673, -1.624753, 3.596775], pan_offset_deg: -23.0}
  - {name: "6R", position_m: [-1.127673, -1.624753, 3.596775], pan_offset_deg: 23.0}
  - {name: "7L", position_m: [2.396973, -1.74993, 3.660483], pan_offset_deg: -23.0}
  - {name: "7R", position_m: [2.396973, -1.74993, 3.660483], pan_offset_deg: 23.0}
  - {name: "8L", position_m: [2.3911163, 0.704523, 3.656286], pan_offset_deg: -23.0}
  - {name: "8R", position_m: [2.3911163, 0.704523, 3.656286], pan_offset_deg: 23.0}
  - {name: "9L", position_m: [2.410183, 2.483713, 3.707655], pan_offset_deg: -23.0}
  - {name: "9R", position_m: [2.410183, 2.483713, 3.707655], pan_offset_deg: 23.0}
  - {name: "10L", position_m: [2.184218, 5.220389, 3.7], pan_offset_deg: -23.0}
  - {name: "10R", position_m: [2.184218, 5.220389, 3.7], pan_offset_deg: 23.0}
