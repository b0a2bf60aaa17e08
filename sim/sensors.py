"""Sensor models (model.md "Sensors"), compiled: IMU, magnetometer, sonar, Optitrack, battery.

All randomness comes in as noise rows drawn from a per-vehicle seeded generator
(`NoiseSource`, `draw_noise`), so a run is reproducible from its seed and
the compiled code keeps no hidden generator.

Measurement vector y (indices below): accelerometer (body specific force,
m/s^2), gyro (body rates, rad/s), magnetometer heading (rad), sonar (m),
Optitrack position in W (m) and attitude (rad), Optitrack valid flag, a "new
Optitrack sample" flag, battery voltage (V).
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from sim import layout as L
from sim.config import SimConfig
from sim.dynamics import battery_voltage
from sim.layout import Layout
from sim.rotation import wrap_angle

# ---------------------------------------------------------------- measurement vector y
MEASUREMENT = Layout("measurement", [
    ("acc_x", "body specific force, m/s^2"), ("acc_y", ""), ("acc_z", ""),
    ("gyro_x", "body rates, rad/s"), ("gyro_y", ""), ("gyro_z", ""),
    ("mag_heading", "rad (NaN: the vehicle has no magnetometer)"),
    ("sonar", "slant range, m (NaN: no sonar)"),
    ("mocap_x", "motion-capture position in W, m"), ("mocap_y", ""), ("mocap_z", ""),
    ("mocap_roll", "motion-capture attitude, rad"), ("mocap_pitch", ""), ("mocap_yaw", ""),
    ("mocap_valid", "1 while tracked"), ("mocap_new", "1 on a fresh sample"),
    ("battery_v", "V"),
])
MEASUREMENT.export(globals(), size_name="NY")

# ---------------------------------------------------------------- sensor parameters sp
SENSOR_PARAMS = Layout("sensor_params", [
    ("s_acc_lsb", "m/s^2"), ("s_acc_std", "m/s^2"), ("s_acc_b", 3, "bias, m/s^2"),
    ("s_gyro_lsb", "rad/s"), ("s_gyro_range", "rad/s"), ("s_gyro_std", "rad/s"), ("s_gyro_b", 3, "bias, rad/s"),
    ("s_mag_std", "rad"), ("s_mag_b", "rad"),
    ("s_son_res", "m"), ("s_son_min", "m"), ("s_son_max", "m"), ("s_son_std0", "m"), ("s_son_grow", "per m"),
    ("s_son_off", "m"),
    ("s_mc_decim", "steps per motion-capture sample"), ("s_mc_delay", "delay in steps (fractional)"),
    ("s_mc_pos_std", "m"), ("s_mc_att_std", "rad"), ("s_mc_scale", ""), ("s_mc_offset", "m"),
    ("s_mc_p_lose", "per-sample probabilities of the dropout Markov chain"), ("s_mc_p_regain", ""),
    ("s_bat_std", "V"),
    ("s_noise_on", "0/1"),
    ("s_acc_alpha", "accelerometer low-pass: 1 - exp(-dt / tau) per step (1: none)"),
    ("s_gyro_alpha", "gyro low-pass, the same"),
    ("s_has_sonar", "0/1: the vehicle file lists a sonar"), ("s_has_mag", "0/1: ... a magnetometer"),
])
SENSOR_PARAMS.export(globals(), size_name="NS")

# ---------------------------------------------------------------- noise row
NOISE = Layout("noise", [
    ("n_acc", 3, "standard normals"), ("n_gyro", 3, ""), ("n_mag", ""), ("n_sonar", ""), ("n_mocap", 6, ""),
    ("n_bat", ""), ("n_gust", 2, "standard normals for the wind gusts"), ("n_uniform", "uniform [0, 1) for dropouts"),
])
NOISE.export(globals(), size_name="NNOISE")

# ---------------------------------------------------------------- sensor state
SENSOR_STATE = Layout("sensor_state", [
    ("ss_step", "tick counter"), ("ss_lost", "1 while the tracker has lost the vehicle"),
    ("ss_held", 6, "held motion-capture output"),
    ("ss_imu", 6, "low-passed specific force and body rates (the IMU's onboard filter state)"),
])
SENSOR_STATE.export(globals(), size_name="NSS")


def sensor_params(cfg: SimConfig) -> np.ndarray:
    s, dt = cfg.sensors, cfg.settings.dt_s
    sp = np.zeros(NS)
    sp[S_ACC_LSB], sp[S_ACC_STD] = s.imu.accel_lsb_m_s2, s.imu.accel_noise_std_m_s2
    sp[S_ACC_B:S_ACC_B + 3] = s.imu.accel_bias_m_s2
    sp[S_GYRO_LSB], sp[S_GYRO_RANGE], sp[S_GYRO_STD] = s.imu.gyro_lsb_rad_s, s.imu.gyro_range_rad_s, s.imu.gyro_noise_std_rad_s
    sp[S_GYRO_B:S_GYRO_B + 3] = s.imu.gyro_bias_rad_s
    sp[S_MAG_STD], sp[S_MAG_B] = s.magnetometer.heading_noise_std_rad, s.magnetometer.heading_bias_rad
    so = s.sonar
    sp[S_SON_RES], sp[S_SON_MIN], sp[S_SON_MAX] = so.resolution_m, so.min_range_m, so.max_range_m
    sp[S_SON_STD0], sp[S_SON_GROW], sp[S_SON_OFF] = so.noise_std_m, so.noise_growth_per_m, so.mount_offset_m
    mc = s.mocap
    sp[S_MC_DECIM] = max(1, round(1.0 / (mc.rate_hz * dt)))
    sp[S_MC_DELAY] = mc.latency_s / dt
    sp[S_MC_POS_STD], sp[S_MC_ATT_STD] = mc.position_noise_std_m, mc.attitude_noise_std_rad
    sp[S_MC_SCALE], sp[S_MC_OFFSET] = mc.height_scale, mc.height_offset_m
    sample_dt = sp[S_MC_DECIM] * dt
    sp[S_MC_P_LOSE] = 1.0 - math.exp(-mc.dropout_rate_hz * sample_dt)
    sp[S_MC_P_REGAIN] = 1.0 if mc.dropout_duration_s <= 0 else 1.0 - math.exp(-sample_dt / mc.dropout_duration_s)
    sp[S_BAT_STD] = s.battery.noise_std_v
    sp[S_NOISE_ON] = 1.0 if s.noise else 0.0
    sp[S_ACC_ALPHA] = 1.0 - math.exp(-dt / s.imu.accel_lowpass_s) if s.imu.accel_lowpass_s > 0 else 1.0
    sp[S_GYRO_ALPHA] = 1.0 - math.exp(-dt / s.imu.gyro_lowpass_s) if s.imu.gyro_lowpass_s > 0 else 1.0
    sp[S_HAS_SONAR] = 1.0 if "sonar" in cfg.vehicle.sensors else 0.0
    sp[S_HAS_MAG] = 1.0 if "magnetometer" in cfg.vehicle.sensors else 0.0
    return sp


def history_length(sp: np.ndarray) -> int:
    """Rows of the Optitrack pose history ring buffer needed for the configured latency."""
    return int(math.ceil(sp[S_MC_DELAY])) + 2


class NoiseSource:
    """The seeded noise rows of one vehicle, one row per control tick (`draw_noise`).

    Row k depends only on the seed and k, never on how the rows are taken (one at a time, in
    blocks, or inside `sim/batch.py`'s fleet loop, which draws from the same generator).

    The cursor (`at`, one int64) is an array so that compiled code can take rows too: `Flight.tick`'s
    compiled `tick_next` reads `rows[at[0]]` and advances it, one call per tick.  A new block retires the old
    block's cursor (set past any block), so a caller still holding the old pair finds it used up, never stale.
    """

    RETIRED = np.iinfo(np.int64).max   # a retired cursor: past the end of every block

    def __init__(self, seed: int, block: int = 4096):
        self.gen = noise_generator(seed)
        self.block = block
        self.rows = np.empty((0, NNOISE))
        self.at = np.zeros(1, dtype=np.int64)

    @property
    def i(self) -> int:
        """The next row's index in `rows`."""
        return int(self.at[0])

    def reserve(self, n: int) -> None:
        """At least n rows drawn past the cursor (a fresh block starts with the rows drawn but not used yet,
        so the stream stays in order)."""
        i = int(self.at[0])
        if i + n > len(self.rows):
            left = len(self.rows) - i
            rows = np.empty((max(self.block, n), NNOISE))
            rows[:left] = self.rows[i:]
            draw_noise(self.gen, rows[left:])
            self.at[0] = self.RETIRED
            self.rows, self.at = rows, np.zeros(1, dtype=np.int64)

    def take(self, n: int) -> np.ndarray:
        """The next n rows (n, NNOISE)."""
        self.reserve(n)
        i = int(self.at[0])
        self.at[0] = i + n
        return self.rows[i:i + n]


def noise_generator(seed: int) -> np.random.Generator:
    """The generator of one vehicle's noise stream (numpy's default PCG64, usable inside numba code)."""
    return np.random.default_rng(seed)


@njit(cache=True, error_model="numpy")
def draw_noise_row(gen, row):
    """One noise row (NOISE layout) from gen: standard normals, the N_UNIFORM slot uniform in [0, 1)."""
    for j in range(NNOISE):
        row[j] = gen.random() if j == N_UNIFORM else gen.standard_normal()


@njit(cache=True, error_model="numpy")
def draw_noise(gen, rows):
    """Fill rows (n, NNOISE) in order, row by row."""
    for k in range(rows.shape[0]):
        draw_noise_row(gen, rows[k])


@njit(cache=True, error_model="numpy")
def _quantize(v, lsb):
    return lsb * math.floor(v / lsb + 0.5)


@njit(cache=True, error_model="numpy")
def measure(x, xd, R, phi, theta, psi, p, sp, hist, ss, noise, y):
    """Sample all sensors at the current state into y.

    x, xd: state and its derivative (xd gives the true acceleration for the
    accelerometer); R, (phi, theta, psi): the state's body-to-world rotation
    (3, 3) and its Euler angles (rad); hist (H, 6): ring buffer of true poses
    for the Optitrack latency; ss: sensor state (step counter, dropout state,
    held sample).
    """
    on = sp[S_NOISE_ON]
    first = ss[SS_STEP] == 0.0

    # accelerometer: specific force in B = R^T (a_W + g e_z), through the IMU's first-order low-pass
    aw0, aw1, aw2 = xd[L.VX], xd[L.VY], xd[L.VZ] + p[L.G]
    for i in range(3):
        f = R[0, i] * aw0 + R[1, i] * aw1 + R[2, i] * aw2
        ss[SS_IMU + i] = f if first else ss[SS_IMU + i] + sp[S_ACC_ALPHA] * (f - ss[SS_IMU + i])
        f = ss[SS_IMU + i] + sp[S_ACC_B + i] + on * sp[S_ACC_STD] * noise[N_ACC + i]
        y[ACC_X + i] = _quantize(f, sp[S_ACC_LSB])
    # gyroscope: body rates (low-passed the same way), saturated at the range
    rng = sp[S_GYRO_RANGE]
    for i in range(3):
        wt = x[L.P + i]
        ss[SS_IMU + 3 + i] = wt if first else ss[SS_IMU + 3 + i] + sp[S_GYRO_ALPHA] * (wt - ss[SS_IMU + 3 + i])
        w = ss[SS_IMU + 3 + i] + sp[S_GYRO_B + i] + on * sp[S_GYRO_STD] * noise[N_GYRO + i]
        w = min(max(w, -rng), rng)
        y[GYRO_X + i] = _quantize(w, sp[S_GYRO_LSB])
    # magnetometer heading
    y[MAG_HEADING] = wrap_angle(psi + sp[S_MAG_B] + on * sp[S_MAG_STD] * noise[N_MAG]) if sp[S_HAS_MAG] != 0.0 \
        else math.nan
    # sonar: slant range to the floor along body -z
    h = x[L.Z] + sp[S_SON_OFF]
    c = R[2, 2] if R[2, 2] > 0.1 else 0.1
    rng_m = h / c
    rng_m += on * (sp[S_SON_STD0] + sp[S_SON_GROW] * max(h, 0.0)) * noise[N_SONAR]
    rng_m = min(max(rng_m, sp[S_SON_MIN]), sp[S_SON_MAX])
    y[SONAR] = _quantize(rng_m, sp[S_SON_RES]) if sp[S_HAS_SONAR] != 0.0 else math.nan
    # battery
    y[BATTERY_V] = battery_voltage(x[L.E], p) + on * sp[S_BAT_STD] * noise[N_BAT]

    # Optitrack: pose history for the latency, a new sample every DECIM steps, held between
    k = int(ss[SS_STEP])
    H = hist.shape[0]
    row = k % H
    hist[row, 0] = x[L.X]
    hist[row, 1] = x[L.Y]
    hist[row, 2] = x[L.Z]
    hist[row, 3] = phi
    hist[row, 4] = theta
    hist[row, 5] = psi
    y[MOCAP_NEW] = 0.0
    decim = int(sp[S_MC_DECIM])
    if k % decim == 0:
        d = sp[S_MC_DELAY]
        di = int(math.floor(d))
        fr = d - di
        k0 = max(k - di, 0)
        k1 = max(k - di - 1, 0)
        r0 = k0 % H
        r1 = k1 % H
        for j in range(6):
            ss[SS_HELD + j] = (1.0 - fr) * hist[r0, j] + fr * hist[r1, j]
        # angle interpolation across the +-pi seam is not needed at 200 Hz: keep the newer sample there
        if abs(hist[r0, 5] - hist[r1, 5]) > math.pi:
            ss[SS_HELD + 5] = hist[r0, 5]
        for j in range(3):
            ss[SS_HELD + j] += on * sp[S_MC_POS_STD] * noise[N_MOCAP + j]
            ss[SS_HELD + 3 + j] += on * sp[S_MC_ATT_STD] * noise[N_MOCAP + 3 + j]
        ss[SS_HELD + 2] = sp[S_MC_SCALE] * ss[SS_HELD + 2] + sp[S_MC_OFFSET]
        ss[SS_HELD + 5] = wrap_angle(ss[SS_HELD + 5])
        # dropouts: two-state Markov chain stepped once per Optitrack sample
        u = noise[N_UNIFORM]
        if ss[SS_LOST] == 0.0:
            if u < sp[S_MC_P_LOSE]:
                ss[SS_LOST] = 1.0
        elif u < sp[S_MC_P_REGAIN]:
            ss[SS_LOST] = 0.0
        y[MOCAP_NEW] = 1.0 - ss[SS_LOST]
    lost = ss[SS_LOST] != 0.0
    for j in range(6):
        y[MOCAP_X + j] = math.nan if lost else ss[SS_HELD + j]
    y[MOCAP_VALID] = 0.0 if lost else 1.0
    ss[SS_STEP] = k + 1
