# The ASEIL lab's ten Optitrack cameras (thesis Table 6, dop.md).
#
# Frame (choice): W of model.md -- x North, y West, z Up, metres, origin on the
# floor at the origin of the flight workspace.  The thesis gives Table 6 "in the
# frame of the DOP plots"; we take that frame to be W (the flyable zone of
# idvd.md's lab drawing, x -1.5..2, y -1.5..1, is in the same frame), so a
# recording's mocap_x/y/z columns are analysed without a transform.
#
# Room (choice): the thesis gives 8.6 x 8.0 m and a 3.7 m mounting limit but not
# where the walls are.  We place an 8.0 (x) x 8.6 (y) m box so that it holds all
# ten cameras and the flyable zone sits in its (+x, -y) corner, as the thesis
# says ("the actual flyable zone is situated at the corner of the room").
description: ASEIL lab, 10 NaturalPoint Optitrack V100:R2 cameras, all aimed at (0, 0, 1)
frame: W
sensor:
  model: NaturalPoint Optitrack V100:R2
  hfov_deg: 46.0          # thesis: 46 deg horizontal
  vfov_deg: 30.0          # thesis: 30 deg vertical
  resolution_px: [640, 480]
  # bearing noise = subpixel_factor x pixel angle (geometric mean of 46/640 and
  # 30/480 deg = 1.17 mrad).  1.0 is the conservative one-pixel figure; marker
  # centroiding typically reaches ~0.1 px.
  subpixel_factor: 1.0
room:
  x_m: [-5.0, 3.0]
  y_m: [-2.0, 6.6]
  ceiling_m: 3.7
  max_mount_height_m: 3.7
  # Table 6 puts camera 9 at 3.708 m, 8 mm above the nominal 3.7 m ceiling.
  survey_tolerance_m: 0.02
flyable_zone:             # idvd.md lab drawing; 3.5 x 2.5 m (thesis: "about 2.6 x 3.6 m")
  x_m: [-1.5, 2.0]
  y_m: [-1.5, 1.0]
  z_m: [0.0, 2.8]         # thesis: the exchange trajectory climbs to 2.8 m
# Thesis: "all ten cameras are centered at a point approximately 1 m above the
# floor at the center of the coordinate frame" (choice: exactly (0, 0, 1)).
default_aim_point_m: [0.0, 0.0, 1.0]
cameras:
  - {name: "1",  position_m: [-4.853995,  5.619800,  3.395093]}
  - {name: "2",  position_m: [-4.173877,  3.953969,  3.383460]}
  - {name: "3",  position_m: [-4.773333,  2.288210,  3.340947]}
  - {name: "4",  position_m: [-4.853995, -1.311777,  3.318943]}
  - {name: "5",  position_m: [-4.798242,  0.6756070, 3.327053]}
  - {name: "6",  position_m: [-1.127673, -1.624753,  3.596775]}
  - {name: "7",  position_m: [ 2.396973, -1.749930,  3.660483]}
  - {name: "8",  position_m: [ 2.3911163, 0.7045230, 3.656286]}
  - {name: "9",  position_m: [ 2.410183,  2.483713,  3.707655]}
  - {name: "10", position_m: [ 2.184218,  5.220389,  3.700000]}
