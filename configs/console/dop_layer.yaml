# The 3D view's DOP layer (backend/dop_layer.py): what it draws at the chosen height over the lab's bounds.
grid_spacing_m: 0.1          # samples at most this far apart (61 x 41 over the 6 m x 4 m lab)
default_layer: PDOP
default_height_m: 1.2        # the thesis' flight height
height_range_m: [0.2, 2.5]   # the slider's range (the cameras stand at 2.6-3.0 m)
height_step_m: 0.1
cache_heights: 32            # layers kept per (height, FOV on/off), least recently used dropped
# DOP bands: below the first level is excellent; each band has its colour, its isoline drawn in the
# colour of the band above it.  Beyond the last level (or fewer than 3 cameras: untracked) in grey.
dop_levels: [1.5, 2.0, 3.0, 5.0, 8.0]
dop_colors: ["#1a9850", "#91cf60", "#d9ef8b", "#fee08b", "#fc8d59", "#d73027"]
untracked_color: "#9e9e9e"
# visible cameras: 0, 1, 2 (not trackable), 3 (least for a position fix), 4, 5, 6 and more
count_colors: ["#000000", "#7f0000", "#d73027", "#fc8d59", "#fee08b", "#91cf60", "#1a9850"]
point_size_m: 0.02         # dots, not a sheet: the vehicles and plans below the layer stay in sight
isoline_thickness: 0.012
