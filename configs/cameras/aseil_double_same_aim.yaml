# What-if (thesis Fig. 44): two cameras at each ASEIL location, both aimed
# exactly like the original (at default_aim_point_m, (0, 0, 1)) -- 20 cameras.
# Room, zone, sensor and aim point come from aseil.yaml.
description: ASEIL what-if, 20 cameras, two per location with the same aim
extends: aseil.yaml
cameras:
  - {name: "1a", position_m: [-4.853995, 5.6198, 3.395093]}
  - {name: "1b", position_m: [-4.853995, 5.6198, 3.395093]}
  - {name: "2a", position_m: [-4.173877, 3.953969, 3.38346]}
  - {name: "2b", position_m: [-4.173877, 3.953969, 3.38346]}
  - {name: "3a", position_m: [-4.773333, 2.28821, 3.340947]}
  - {name: "3b", position_m: [-4.773333, 2.28821, 3.340947]}
  - {name: "4a", position_m: [-4.853995, -1.311777, 3.318943]}
  - {name: "4b", position_m: [-4.853995, -1.311777, 3.318943]}
  - {name: "5a", position_m: [-4.798242, 0.675607, 3.327053]}
  - {name: "5b", position_m: [-4.798242, 0.675607, 3.327053]}
  - {name: "6a", position_m: [-1.127673, -1.624753, 3.596775]}
  - {name: "6b", position_m: [-1.127673, -1.624753, 3.596775]}
  - {name: "7a", position_m: [2.396973, -1.74993, 3.660483]}
  - {name: "7b", position_m: [2.396973, -1.74993, 3.660483]}
  - {name: "8a", position_m: [2.3911163, 0.704523, 3.656286]}
  - {name: "8b", position_m: [2.3911163, 0.704523, 3.656286]}
  - {name: "9a", position_m: [2.410183, 2.483713, 3.707655]}
  - {name: "9b", position_m: [2.410183, 2.483713, 3.707655]}
  - {name: "10a", position_m: [2.184218, 5.220389, 3.7]}
  - {name: "10b", position_m: [2.184218, 5.220389, 3.7]}
