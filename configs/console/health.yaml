# What the console's health lights mean (green ok, amber warn, red act now).
battery:                     # as a fraction of the usable range v_empty..v_full of the vehicle's battery file
  warn_fraction: 0.4         # Qball: 11.4 V; about 8 min of hover left (20 min pack): plan the landing
  critical_fraction: 0.2     # Qball: 11.0 V; land now (the manual's cut-off is v_empty, 10.6 V)
  critical_hold_s: 2.0       # the station lands when the voltage stays below critical this long (a current spike sags it)
loop:
  window_s: 10               # deadline misses counted over the last 10 s
  warn_miss_fraction: 0.0    # any miss in the window: amber
  bad_miss_fraction: 0.01    # more than 1 % of the ticks in the window late: red
telemetry:
  stale_s: 2.0               # no telemetry frame for 2 s: red
