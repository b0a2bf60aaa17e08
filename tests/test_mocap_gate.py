"""The plausibility gate (backend/natnet/gate.py) and the NatNet client's source filter.

The gate is judged on simulated flights it was not configured from (the defaults of configs/natnet/default.yaml
against the thesis' scenarios 1-3: a ground track, height steps, heading turns; frames at the Optitrack's 100 Hz with its noise): every genuine frame is trusted.
Forged frames are the issue-21 attack: 500 Hz, a pose walking away from the vehicle; among genuine frames
each one is refused and the track holds, alone they make the gate latch `diverged` after its window, not before.
"""
import functools
import math
import socket
import time

import numpy as np
import pytest

from backend.natnet import protocol as P
from backend.natnet.client import NatNetClient
from backend.natnet.config import FrameConversion, load_natnet_config
from backend.natnet.gate import PoseGate, attitude_acceleration
from backend.natnet.server import NatNetServer
from sim.mission import load_waypoint_mission
from sim.scenario import fly_mission

CFG = load_natnet_config()
PL = CFG.plausibility
LAB = ((-3.5, -2.5, -0.5), (3.5, 2.5, 2.5))       # configs/server.yaml lab_bounds_m plus the 0.5 m margin
MOCAP_DT = 0.01                                    # Optitrack frames at 100 Hz


@functools.lru_cache(maxsize=None)
def _frames(mission: str) -> dict:
    """A simulated flight as the station sees it: 100 Hz frames of the true pose with the Optitrack's noise,
    and the estimated attitude the vehicle reports."""
    rec = fly_mission(load_waypoint_mission(mission), duration_s=40).recording
    step = int(round(MOCAP_DT / (rec["t"][1] - rec["t"][0])))
    rng = np.random.default_rng(11)
    sel = slice(0, None, step)
    pos = np.column_stack([rec["true_x"][sel], rec["true_y"][sel], rec["true_z"][sel]])
    pos = pos + rng.normal(0.0, 0.0005, pos.shape)
    return {"t": rec["t"][sel], "pos": pos, "yaw": rec["true_yaw"][sel], "roll": rec["est_roll"][sel],
            "pitch": rec["est_pitch"][sel]}


@pytest.fixture(scope="module", params=["scenario1", "scenario2", "scenario3"])
def flight(request):
    return _frames(request.param)


def _fly(gate, f, upto=None):
    n = len(f["t"]) if upto is None else upto
    refused = 0
    for k in range(n):
        acc = attitude_acceleration(f["roll"][k], f["pitch"][k], f["yaw"][k])
        r = gate.offer(f["pos"][k], f["yaw"][k], f["t"][k], acc)
        refused += r not in ("", "acquiring")
        gate.check(f["t"][k])
    return refused


def test_a_clean_flight_is_never_refused(flight):
    gate = PoseGate(PL, LAB)
    assert _fly(gate, flight) == 0, gate.health()
    h = gate.health()
    assert h["trusted"] and h["rejected_total"] == 0 and h["diverged"] == ""
    assert h["accepted"] == len(flight["t"]) - PL.acquire_frames + 1
    # it did move: the gate was judging a flight, not a vehicle on the floor
    assert max(np.ptp(flight["pos"], axis=0).max(), np.ptp(flight["yaw"])) > 0.4


def test_forged_frames_among_genuine_ones_are_refused_then_the_gate_stops_trusting(flight):
    """The attack from Motive's own address (a spoofed source): each forged frame is refused, none is flown
    on, and within the window the share refused says two streams feed one body: diverged."""
    gate = PoseGate(PL, LAB)
    k0 = len(flight["t"]) // 2
    _fly(gate, flight, k0)
    t0, p0 = flight["t"][k0], flight["pos"][k0]
    trusted_forged = 0
    k = k0
    while not gate.diverged:
        acc = attitude_acceleration(flight["roll"][k], flight["pitch"][k], flight["yaw"][k])
        assert gate.offer(flight["pos"][k], flight["yaw"][k], flight["t"][k], acc) == ""
        for j in range(5):          # 500 Hz of forged frames walking to (-2.4, 2.3) m away in 3 s
            t = flight["t"][k] + 0.001 + j * 0.0018
            fake = p0 + np.array([-2.4, 2.3, 0.0]) * min((t - t0) / 3.0, 1.0) + np.array([0.3, -0.3, 0.0])
            trusted_forged += gate.offer(fake, flight["yaw"][k], t, acc) == ""
            gate.check(t)
        k += 1
    assert trusted_forged == 0 and flight["t"][k] - t0 <= PL.divergence_window_s
    assert "implausible" in gate.diverged and "diverged from the prediction" in gate.diverged and not gate.trusted
    assert gate.health()["rejected"]["jump"] >= 5


def test_a_forged_track_that_walks_the_vehicle_away_smoothly_disagrees_with_the_imu(flight):
    """Motive itself replaced by a forger that starts on the vehicle and pulls away at 1 m/s while the vehicle
    hovers (its attitude says no acceleration): every frame passes the step checks, the IMU check does not."""
    gate = PoseGate(PL, LAB)
    k0 = len(flight["t"]) // 2
    _fly(gate, flight, k0)
    t0, p0 = flight["t"][k0 - 1], flight["pos"][k0 - 1]
    k = k0
    while not gate.diverged:
        t = flight["t"][k]
        s = min(t - t0, 0.5)
        fake = p0 + np.array([-0.7, 0.7, 0.0]) * (s * s)        # 1.4 m/s^2 for 0.5 s, then coasting
        acc = attitude_acceleration(flight["roll"][k], flight["pitch"][k], flight["yaw"][k])
        gate.offer(fake, flight["yaw"][k], t, acc)
        gate.check(t)
        k += 1
        assert t - t0 < 2.0, gate.health()
    assert "the IMU disagrees" in gate.diverged
    # caught before the track was pulled 0.3 m away (the clean flights' worst unexplained velocity change over
    # the window is about 0.1 m/s, the tolerance 0.5 m/s)
    assert np.hypot(*(fake - p0)[:2]) < 0.3


def test_forged_frames_alone_make_the_gate_diverge_after_its_window(flight):
    gate = PoseGate(PL, LAB)
    k0 = len(flight["t"]) // 2
    _fly(gate, flight, k0)
    t0, p0 = flight["t"][k0 - 1], flight["pos"][k0 - 1]
    t = t0
    while not gate.diverged:
        t += 0.002
        gate.offer(p0 + np.array([-2.4, 2.3, 0.0]) * min((t - t0) / 3.0, 1.0) + 0.3, 0.0, t)
        gate.check(t)
        assert t - t0 < 1.0
    # every forged frame refused: the share refused within the window says diverged, at the latest when no
    # plausible frame came for the whole window
    assert t - t0 <= PL.divergence_window_s + 0.01
    assert not gate.trusted and "diverged from the prediction" in gate.diverged
    # latched: genuine frames again do not restore trust until a reset (a new flight)
    assert gate.offer(p0, 0.0, t + 0.01) != ""
    gate.reset()
    for j in range(PL.acquire_frames):
        r = gate.offer(p0, 0.0, t + 0.02 + j * MOCAP_DT)
    assert r == "" and gate.trusted


def test_a_pose_outside_the_bounds_or_jumping_is_refused_by_reason():
    gate = PoseGate(PL, LAB)
    for j in range(PL.acquire_frames):
        gate.offer((0.0, 0.0, 1.0), 0.0, j * MOCAP_DT)
    t = PL.acquire_frames * MOCAP_DT
    assert gate.offer((12.0, 0.0, 1.0), 0.0, t) == "outside"           # beyond the lab and the layout's 10 m
    assert gate.offer((0.5, 0.0, 1.0), 0.0, t) == "jump"               # 0.5 m in 10 ms
    assert gate.offer((0.0, 0.0, 1.0), 1.0, t) == "jump"               # a heading flip
    assert gate.health()["rejected"] == {"outside": 1, "jump": 2}
    assert gate.offer((0.001, 0.0, 1.0), 0.0, t) == ""
    # 4 m/s, each step within the jump limit: refused once the track's velocity would exceed 3 m/s
    verdicts = [gate.offer((0.001 + 0.04 * j, 0.0, 1.0), 0.0, t + 0.01 * j) for j in range(1, 12)]
    assert "velocity" in verdicts and verdicts.index("velocity") < 10, verdicts


def test_the_attitude_prediction_points_the_way_the_vehicle_accelerates():
    """Dead reckoning over the gate's window from the true track of the flight that moves horizontally
    (scenario 1's ground track): with the acceleration the attitude gives (model.md: x'' = g theta,
    y'' = -g phi in the heading frame) it ends nearer the truth than without."""
    flight = _frames("scenario1")
    t, p = flight["t"], flight["pos"]
    n = int(round(PL.divergence_window_s / MOCAP_DT))
    err_with, err_without = [], []
    for k in range(5, len(t) - n, 7):
        v = (p[k] - p[k - 5]) / (t[k] - t[k - 5])
        q_with, q_without, vw = p[k].copy(), p[k].copy(), v.copy()
        for j in range(k, k + n):
            ax, ay = attitude_acceleration(flight["roll"][j], flight["pitch"][j], flight["yaw"][j])
            dt = t[j + 1] - t[j]
            q_with[:2] += vw[:2] * dt + 0.5 * np.array([ax, ay]) * dt * dt
            vw[:2] += np.array([ax, ay]) * dt
            q_without[:2] += v[:2] * dt
        err_with.append(np.hypot(*(q_with - p[k + n])[:2]))
        err_without.append(np.hypot(*(q_without - p[k + n])[:2]))
    assert np.mean(err_with) < 0.8 * np.mean(err_without), (np.mean(err_with), np.mean(err_without))


def test_attitude_acceleration_signs():
    # pitch nose-down... positive pitch accelerates along the heading, positive roll to the right (-y at yaw 0)
    assert attitude_acceleration(0.0, 0.1, 0.0) == pytest.approx((0.981, 0.0))
    assert attitude_acceleration(0.1, 0.0, 0.0) == pytest.approx((0.0, -0.981))
    assert attitude_acceleration(0.0, 0.1, math.pi / 2) == pytest.approx((0.0, 0.981), abs=1e-12)
    assert attitude_acceleration(math.nan, 0.1, 0.0) == (0.0, 0.0)


# --------------------------------------------------------------------------- the source filter
def _can_bind(addr):
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind((addr, 0))
        return True
    except OSError:
        return False


def test_frames_from_another_address_than_motives_are_dropped_and_counted():
    if not _can_bind("127.0.0.2"):
        pytest.skip("this machine's loopback has no 127.0.0.2")
    cfg = CFG
    server = NatNetServer("127.0.0.1", 0, cfg).start()
    client = NatNetClient("127.0.0.1", cfg, server.port).start()
    conv = FrameConversion(cfg.frame)
    forger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    forger.bind(("127.0.0.2", 0))
    try:
        assert client.health()["local_address"] == "127.0.0.1"      # the interface that reaches Motive, not all
        target = client._cmd.getsockname()
        true_pos, fake_pos = conv.from_w((0.2, 0.1, 1.0), (0, 0, 0))[0], conv.from_w((-2.4, 2.3, 1.0), (0, 0, 0))[0]
        deadline = time.monotonic() + 20
        k = 0
        seen = []
        while (client.rejected_source < 50 or len(seen) < 20) and time.monotonic() < deadline:
            k += 1
            server.publish(P.FrameOfData(k, [P.RigidBodySample(1, true_pos, (0, 0, 0, 1))], timestamp_s=k * 0.01))
            for j in range(5):
                forger.sendto(P.encode_frame(P.FrameOfData(10_000 + k, [P.RigidBodySample(1, fake_pos, (0, 0, 0, 1))]),
                                             (4, 1)), target)
            seen += client.drain()
            time.sleep(0.01)
        h = client.health()
        assert h["rejected_source"] >= 50 and h["last_rejected_source"].startswith("127.0.0.2:")
        assert h["source_rejected_recently"]
        assert seen and all(s.frame < 10_000 for s in seen)
        assert all(s.position_w == pytest.approx([0.2, 0.1, 1.0], abs=1e-6) for s in seen)
    finally:
        forger.close()
        client.close()
        server.close()


def test_stamps_that_leap_ahead_of_the_arrivals_do_not_widen_the_gate(tmp_path):
    """The gate times frames by Motive's stamps (a burst keeps its frame period), but a stream whose stamps
    run ahead of the arrivals is timed by arrival: a forger cannot buy a 3 m jump allowance with its clock."""
    from backend.link.vehicle import LinkVehicle
    from backend.natnet.client import MocapSample

    client = NatNetClient("127.0.0.1", CFG, 1)            # not started: the samples are fed by hand
    v = LinkVehicle("server", "tcpip://127.0.0.1:0", mocap=client)
    try:
        def at(stamp, arrived):
            return v._gate_time(MocapSample(np.zeros(3), (0.0, 0.0, 0.0), True, arrived, 0, stamp, None, 0.0))
        t0 = at(100.0, 5.0)
        assert at(100.01, 5.0001) - t0 == pytest.approx(0.01)       # a burst: the frame period
        t1 = at(100.9, 5.0101)                                      # 0.89 s of stamp in 10 ms of arrival
        assert t1 - (t0 + 0.01) == pytest.approx(0.01, abs=1e-6)
    finally:
        v.close()
