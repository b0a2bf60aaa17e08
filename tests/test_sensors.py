"""Sensor models: resolutions, latency, scale error, dropouts, seeding (model.md sensor table)."""
import math

import numpy as np
import pytest

from sim import layout as L
from sim import sensors as S
from sim.dynamics import derivatives, rotation
from sim.rotation import euler_from_rotmat
from sim.vehicle import initial_state, vehicle_params


def sensors_for(cfg, **mocap):
    c = cfg.model_copy(update={"sensors": cfg.sensors.model_copy(update={
        "mocap": cfg.sensors.mocap.model_copy(update=mocap)})})
    sp = S.sensor_params(c)
    return c, sp, np.zeros((S.history_length(sp), 6)), np.zeros(S.NSS)


def sample(x, p, sp, hist, ss, noise=None, u=None):
    xd = np.zeros(L.NX)
    derivatives(x, np.full(4, 0.05) if u is None else u, np.zeros(3), p, xd)
    y = np.zeros(S.NY)
    R = rotation(x, p)
    S.measure(x, xd, R, *euler_from_rotmat(R), p, sp, hist, ss, np.zeros(S.NNOISE) if noise is None else noise, y)
    return y


def test_at_rest_accelerometer_reads_plus_g(cfg):
    c, sp, hist, ss = sensors_for(cfg)
    p = vehicle_params(c)
    y = sample(initial_state(p), p, sp, hist, ss)
    lsb = 3.33e-3 * 9.80665                        # 3.33 mg/LSB
    assert y[S.ACC_Z] == pytest.approx(round(9.81 / lsb) * lsb)
    assert abs(y[S.ACC_Z] - 9.81) <= lsb / 2 and y[S.ACC_X] == 0 and y[S.ACC_Y] == 0
    assert y[S.SONAR] == pytest.approx(0.15)       # below the minimum range it reads the minimum


def test_gyro_resolution_and_range(cfg):
    c, sp, hist, ss = sensors_for(cfg)
    p = vehicle_params(c)
    y = sample(initial_state(p, position=(0, 0, 1), rates=(0.1, 3.0, -0.0001)), p, sp, hist, ss)
    lsb = math.radians(0.0125)
    assert y[S.GYRO_X] == pytest.approx(round(0.1 / lsb) * lsb)
    assert y[S.GYRO_Y] == pytest.approx(round(math.radians(75) / lsb) * lsb, abs=lsb)   # saturated at +-75 deg/s
    assert y[S.GYRO_Z] == 0.0                      # below half an LSB


def test_sonar_quantised_to_1cm_and_noise_grows_with_height(cfg):
    c, sp, hist, ss = sensors_for(cfg)
    p = vehicle_params(c)
    y = sample(initial_state(p, position=(0, 0, 1.234)), p, sp, hist, ss)
    assert y[S.SONAR] == pytest.approx(1.23)
    rng = np.random.default_rng(0)
    stds = []
    for h in (0.5, 2.0):
        vals = []
        for n in rng.standard_normal((2000, S.NNOISE)):
            vals.append(sample(initial_state(p, position=(0, 0, h)), p, sp, hist, ss, n)[S.SONAR])
        stds.append(np.std(vals))
    # std = 0.003 + 0.01 h: 0.008 m at 0.5 m, 0.023 m at 2 m
    assert stds[0] == pytest.approx(0.008, rel=0.2) and stds[1] == pytest.approx(0.023, rel=0.15)


def test_mocap_100hz_with_10ms_latency(cfg):
    c, sp, hist, ss = sensors_for(cfg)
    p = vehicle_params(c)
    xs = []
    for k in range(20):                            # vehicle moving along x at 1 m/s, sampled at 200 Hz
        x = initial_state(p, position=(0.005 * k, 0, 1))
        xs.append(sample(x, p, sp, hist, ss)[[S.MOCAP_X, S.MOCAP_NEW]])
    xs = np.array(xs)
    assert np.all(xs[::2, 1] == 1) and np.all(xs[1::2, 1] == 0)     # a new sample every other tick
    k = 10
    assert xs[k, 0] == pytest.approx(0.005 * k - 0.010)              # 10 ms old
    assert xs[k + 1, 0] == xs[k, 0]                                  # held between samples


def test_mocap_height_scale_error(cfg):
    c, sp, hist, ss = sensors_for(cfg, height_scale=1.26, height_offset_m=0.13)
    p = vehicle_params(c)
    for _ in range(4):
        y = sample(initial_state(p, position=(0, 0, 1.0)), p, sp, hist, ss)
    assert y[S.MOCAP_Z] == pytest.approx(1.26 * 1.0 + 0.13)


def test_mocap_dropouts_blank_the_sample(cfg):
    c, sp, hist, ss = sensors_for(cfg, dropout_rate_hz=2.0, dropout_duration_s=0.2)
    p = vehicle_params(c)
    rng = np.random.default_rng(1)
    lost = []
    for n in rng.standard_normal((20000, S.NNOISE)):
        n[S.N_UNIFORM] = rng.random()
        y = sample(initial_state(p, position=(0, 0, 1)), p, sp, hist, ss, n)
        lost.append(y[S.MOCAP_VALID] == 0)
        assert (y[S.MOCAP_VALID] == 0) == math.isnan(y[S.MOCAP_X])
    # two-state chain: lost fraction = rate * duration / (1 + rate * duration) = 0.4 / 1.4
    assert np.mean(lost) == pytest.approx(0.4 / 1.4, abs=0.06)


def test_noise_source_is_seeded():
    a, b = S.NoiseSource(7), S.NoiseSource(7)
    assert np.array_equal(a.take(5000), b.take(5000))
    assert not np.array_equal(S.NoiseSource(8).take(10), S.NoiseSource(7).take(10))


def test_noise_stream_is_independent_of_how_it_is_taken():
    """Row k is a function of the seed and k: taken one by one, in blocks or across a refill, the same rows."""
    whole = S.NoiseSource(3, block=64).take(200)
    src = S.NoiseSource(3, block=64)
    parts = np.vstack([src.take(1), src.take(60), src.take(5), src.take(100), src.take(34)])
    assert np.array_equal(parts, whole)
    # and it is numpy's generator drawn row by row: normals, the N_UNIFORM slot uniform
    gen = np.random.default_rng(3)
    for k in range(3):
        row = [gen.random() if j == S.N_UNIFORM else gen.standard_normal() for j in range(S.NNOISE)]
        assert np.array_equal(whole[k], row)
