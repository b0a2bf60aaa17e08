"""Issue 21's attacks, flown against the emulated Qball as the lab flies it (the station built as `qball serve
--vehicle-kind qball --link ... --natnet ...` builds it, the emulator's Optitrack streaming NatNet; the fixture is
tests/test_lab_station.py's): after each one the vehicle is where it should be, or has landed (the onboard
state machine landed, on the floor, motors at idle), and /health says why.

1. forged frames from another address (127.0.0.2) at 500 Hz for 6 s: dropped at the socket, the vehicle holds
   its hover, /health warns naming the sender; Land then lands it;
2. a second stream from Motive's own address (a forger on Motive's machine, or a swapped trackable): the
   gate refuses it, the pose is no longer trusted, the station and the vehicle land; /health is red;
3. the Optitrack puts the vehicle 15 m away, beyond what the link layout can carry: refused, the vehicle lands;
4. a command the layout cannot carry (a NaN set-point from a broken reference): replaced by the land command,
   the vehicle lands, /health is red while it lasts.
"""
import math
import socket
import threading
import time

import numpy as np
import pytest

from backend.natnet import protocol as P
from backend.natnet.config import FrameConversion, FrameSettings
from sim.guidance import waypoints as W

from server_fixtures import wait_for
from test_lab_station import WAIT_S, _hover, _tel, _until, lab  # noqa: F401 (the fixture)

pytestmark = [pytest.mark.e2e, pytest.mark.slow]
FORGE_HZ = 500.0
HOLD_M = 0.15           # the hover is held within this of where it was (the emulator's own hover wobble: mm)


def _landed_on_board(emu) -> bool:
    f = emu.onboard.flight
    idle = f.sim.vehicle.pwm_min + 1e-9
    return f.state == W.ST_LANDED and f.x[2] < 0.05 and bool(np.all(f.u <= idle))


def _forged_frame(emu, k, pos_w, yaw=0.0):
    pos, quat = emu.mocap_out.conversion.from_w(pos_w, (0.0, 0.0, yaw))
    return P.FrameOfData(900_000 + k, [P.RigidBodySample(emu.mocap_out.server.body.id, pos, quat)],
                         timestamp_s=emu.onboard.flight.t)


def _walk(start, t):
    """The issue's forged track: from 0.3 m beside the vehicle to (-2.4, 2.3) m away in 3 s."""
    s = min(t / 3.0, 1.0)
    return (start[0] + 0.3 - 2.4 * s, start[1] - 0.3 + 2.3 * s, start[2])


def _forge(send, duration_s, stop):
    """send(k, t) at FORGE_HZ for duration_s (or until stop); the number sent."""
    k, t0 = 0, time.monotonic()
    while not stop.is_set() and (t := time.monotonic() - t0) < duration_s:
        send(k, t)
        k += 1
        time.sleep(max(0.0, t0 + k / FORGE_HZ - time.monotonic()))
    return k


def _land_and_wait(c, h, emu):
    r = c.post("/api/vehicle/land", headers=h)
    assert r.status_code == 200
    wait_for(lambda: _landed_on_board(emu), timeout=WAIT_S, period=0.1)


def test_forged_frames_from_another_address_are_dropped_and_land_still_lands(lab):
    state, c, emu = lab
    try:
        forger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        forger.bind(("127.0.0.2", 0))
    except OSError:
        pytest.skip("this machine's loopback has no 127.0.0.2")
    h = _hover(c)
    f = emu.onboard.flight
    start = f.x[:3].copy()
    target = state.session.vehicle.mocap.client._cmd.getsockname()     # the lab's one NatNet client
    stop, worst = threading.Event(), [0.0]

    def watch():
        while not stop.is_set():
            worst[0] = max(worst[0], float(np.hypot(*(f.x[:2] - start[:2]))))
            time.sleep(0.01)
    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    try:
        sent = _forge(lambda k, t: forger.sendto(P.encode_frame(_forged_frame(emu, k, _walk(start, t)), (4, 1)),
                                                 target), 6.0, threading.Event())
        health = c.get("/health")
    finally:
        stop.set()
        watcher.join(5)
        forger.close()
    assert worst[0] < HOLD_M, f"the vehicle moved {worst[0]:.3f} m under the attack"
    assert _tel(c)["fsm_state"] in (W.ST_HOVER, W.ST_CONT_HOVER)
    body = health.json()
    assert health.status_code == 200 and body["status"] == "warning", body
    s = body["safety"]["qb1"]
    assert s["mocap_refused"].get("source", 0) > sent // 2 and s["mocap_untrusted_sender"].startswith("127.0.0.2:")
    assert s["pose_source"].startswith("NatNet 127.0.0.1:") and s["mocap_trusted"]
    assert any("127.0.0.2" in p and "not Motive" in p for p in body["problems"])
    _land_and_wait(c, h, emu)
    assert W.LAND_REASONS[int(f.fm[W.FM_LAND_REASON])] == "land_command"


def test_a_second_stream_from_motives_address_is_refused_and_the_vehicle_lands(lab):
    state, c, emu = lab
    _hover(c)
    f = emu.onboard.flight
    start = f.x[:3].copy()
    server = emu.mocap_out.server
    stop = threading.Event()
    forging = threading.Thread(target=_forge, args=(lambda k, t: server.publish(_forged_frame(emu, k, _walk(start, t))),
                                                    6.0, stop), daemon=True)
    forging.start()
    try:
        tel = _until(c, lambda t: t["land_reason_name"] == "mocap_lost", "landing for motion capture not trusted")
        r = c.get("/health")
        wait_for(lambda: _landed_on_board(emu), timeout=WAIT_S, period=0.1)
    finally:
        stop.set()
        forging.join(10)
    body = r.json()
    assert r.status_code == 503 and body["status"] == "error", body
    assert any("motion capture not trusted" in p and "diverged from the prediction" in p for p in body["problems"])
    s = body["safety"]["qb1"]
    assert s["mocap_diverged"] and sum(s["mocap_refused"].values()) > 0 and s["pose_source"] == "none"
    assert tel["link"]["mocap"]["gate"]["diverged"]
    # it landed where it was: the forged track never moved it
    assert np.hypot(*(f.x[:2] - start[:2])) < HOLD_M


def test_a_pose_beyond_the_layouts_range_is_refused_and_the_vehicle_lands(lab):
    state, c, emu = lab
    _hover(c)
    f = emu.onboard.flight
    start = f.x[:3].copy()
    # the lab's Optitrack now says the vehicle is 15 m North (beyond the lab and the layout's +-10 m)
    frame = emu.mocap_out.server.cfg.frame
    emu.mocap_out.conversion = FrameConversion(FrameSettings(w_from_optitrack=frame.w_from_optitrack,
                                                             origin_in_w_m=[-15.0, 0.0, 0.0]))
    tel = _until(c, lambda t: t["land_reason_name"] == "mocap_lost", "landing for a pose out of range")
    r = c.get("/health")
    wait_for(lambda: _landed_on_board(emu), timeout=WAIT_S, period=0.1)
    body = r.json()
    assert r.status_code == 503 and any("motion capture not trusted" in p for p in body["problems"]), body
    assert body["safety"]["qb1"]["mocap_refused"].get("outside", 0) > 0
    assert tel["link"]["mocap"]["gate"]["rejected"].get("outside", 0) > 0
    # no command went up with the pose it could not carry, and none was refused on the way
    h = tel["link"]
    assert h["tx_rejected"] == 0 and h["commands"]["replaced_by_land"] == 0
    assert np.hypot(*(f.x[:2] - start[:2])) < HOLD_M


def test_a_command_the_layout_cannot_carry_becomes_the_land_command(lab):
    state, c, emu = lab
    _hover(c)
    f = emu.onboard.flight
    v = state.session.vehicle

    def broken_reference():
        v.set_input("guidance", 1.0)
        v.set_reference((math.nan, 0.0, 0.5), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    state.session.call(broken_reference)
    wait_for(lambda: f.state in (W.ST_LANDING, W.ST_LANDED), timeout=WAIT_S, period=0.05)
    r = c.get("/health")
    body = r.json()
    assert r.status_code == 503 and any("commands refused" in p and "cmd_x = NaN" in p and "land command" in p
                                        for p in body["problems"]), body
    assert body["safety"]["qb1"]["commands"]["replaced_by_land"] > 0
    wait_for(lambda: _landed_on_board(emu), timeout=WAIT_S, period=0.1)
    assert _tel(c)["link"]["tx_rejected"] == 0          # every command went up: none refused by the endpoint
