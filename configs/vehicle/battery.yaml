# Two 3-cell 2500 mAh LiPo packs in parallel (model.md sensor table): 11.1 V nominal,
# 2 x 2.5 Ah x 11.1 V = 55.5 Wh = 199.8 kJ; about 20 min of flight.
v_full_v: 12.6
v_empty_v: 10.6          # the manual's threshold
v_reference_v: 11.1      # K of Table 4 taken at the nominal voltage (diagnosis.md battery_sag)
energy_j: 199800.0
# Hover: 4 rotors at 3.43 N; c * 4 * 3.43^1.5 + idle = 166 W gives 1200 s on the pack.
power_coeff_w_per_n15: 6.1
power_idle_w: 10.0
