"""Real-log timing (sim/diagnosis/timing.py): every check stays available and a motion-capture latency is found.

One closed-loop flight of the generator's routine mission is re-logged as logs
made elsewhere are: a tracker at its own rate, phase and clock drift, time
stamp jitter, lost rows, stale IMU rows.  Expected latency: the tracker's
latency plus the wait for the next log row (uniform over one 5 ms row: +2.5 ms
on average); the issue asks for 20 % of the latency.
"""
import numpy as np
import pytest

from sim.config import load_sim_config
from sim.control.gains import gains_for
from sim.diagnosis import diagnose
from sim.diagnosis import timing as T
from sim.diagnosis.generate import fly, load_generator_config

pytestmark = pytest.mark.slow       # real-log timing cases, each a full diagnosis

ROW_S = 0.005


@pytest.fixture(scope="module")
def flight():
    sim = load_sim_config()
    return fly(load_generator_config().mission, sim, gains_for(sim.vehicle), seed=5)


VARIANTS = {   # name: (latency s, how the log is made)
    "tracker_120hz_off_phase": (0.045, lambda r, g: T.mocap_stream(r, 120.0, 0.0021, 0.0, 0.045, rng=g)),
    "tracker_drifting_300ppm": (0.025, lambda r, g: T.mocap_stream(r, 100.0, 0.0007, 300.0, 0.025, rng=g)),
    "time_stamp_jitter_0.3ms": (0.030, lambda r, g: T.jitter_time(T.mocap_stream(r, 100.0, 0.0013, 0.0, 0.030, rng=g),
                                                                  0.0003, g)),
    "rows_dropped_2pc": (0.050, lambda r, g: T.drop_rows(T.mocap_stream(r, 100.0, 0.0, 0.0, 0.050, rng=g), 0.02, g)),
    "imu_rows_held_2pc": (0.020, lambda r, g: T.hold_imu_rows(T.mocap_stream(r, 100.0, 0.0, 0.0, 0.020, rng=g),
                                                              0.02, g)),
    "tracker_240hz_imu_held_100hz": (0.035, lambda r, g: T.hold_imu_rows(
        T.mocap_stream(r, 240.0, 0.0, 0.0, 0.035, rng=g), 0.5, g)),
}


@pytest.mark.parametrize("name", list(VARIANTS))
def test_real_log_timing_keeps_every_check_and_finds_the_latency(flight, name):
    latency, make = VARIANTS[name]
    rec = make(flight, np.random.default_rng(7))
    res = diagnose(rec.without_truth(), name=name)
    assert res["data"]["consistency_rows"] > 200
    assert res["selection"]["untestable"] == {}
    found = {f["effect"]: f for f in res["findings"]}
    assert "mocap_latency" in found, res["findings"]
    expected = latency + 0.5 * ROW_S
    assert found["mocap_latency"]["parameters"]["delay_s"] == pytest.approx(expected, rel=0.2)
