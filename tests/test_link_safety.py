"""Land and Abort always arrive; a stale command is never resent (backend/link/stream.py, vehicle.py).

Over loopback with a raw peer playing the vehicle: a command the loop stops renewing goes silent after
`tx_max_age_s` (so the vehicle's watchdog lands it), an implausible one is never replaced by the previous one,
and a land/abort command goes out at once, ahead of queued commands, and keeps being sent.
"""
import math
import socket
import time

import numpy as np
import pytest

from backend.link.faultpeer import RawPeer
from backend.link.layout import Codec, load_link_config
from backend.link.stream import StreamEndpoint
from backend.link.vehicle import LinkVehicle
from sim.guidance import waypoints as W

from conftest import command

WAIT_S = 10.0


@pytest.fixture
def link():
    return load_link_config()


@pytest.fixture
def endpoint(link):
    tx, rx = Codec(link.host_to_qball, link.byte_order), Codec(link.qball_to_host, link.byte_order)
    e = StreamEndpoint("server", "tcpip://127.0.0.1:0", rx, tx, link.timing, tx_rate_hz=200.0,
                       tx_max_age_s=link.timing.tx_max_age_s).start()
    yield e, tx
    e.close()


def _peer(e):
    p = RawPeer.connect(e.port)
    assert e.wait_for(lambda: e.connected, WAIT_S)
    return p


def _drain(p, codec, quiet_s):
    """Every message until the stream has been quiet for quiet_s."""
    p.sock.settimeout(quiet_s)
    out = []
    try:
        while True:
            out.append(p.recv_message(codec))
    except (socket.timeout, TimeoutError):
        return out


def test_a_command_not_renewed_goes_silent_instead_of_being_resent(endpoint, link):
    e, tx = endpoint
    p = _peer(e)
    assert e.set_tx(command(tx, throttle_stick=0.6, cmd_z=0.5))
    got = _drain(p, tx, quiet_s=0.5)        # the loop stopped: silence after tx_max_age_s (50 ms)
    assert 1 <= len(got) and all(m[tx.index["throttle_stick"]] == 0.6 for m in got)
    assert _drain(p, tx, quiet_s=0.3) == [] and e.health()["tx_stale_withheld"] > 0
    p.close()


def test_an_implausible_command_stops_the_sending_never_the_previous_one_again(endpoint):
    e, tx = endpoint
    p = _peer(e)
    assert e.set_tx(command(tx, cmd_z=0.5))
    assert p.recv_message(tx)[tx.index["cmd_z"]] == 0.5
    assert not e.set_tx(command(tx, cmd_z=0.5, cmd_x=-580.0))
    _drain(p, tx, quiet_s=0.3)                # what was already on its way
    assert _drain(p, tx, quiet_s=0.3) == [] and e.health()["tx_rejected"] == 1
    p.close()


def test_a_safety_command_goes_ahead_of_queued_ones_and_keeps_being_sent(endpoint):
    e, tx = endpoint
    p = _peer(e)
    land = command(tx, land=1.0, fsm_state=W.ST_LANDING)
    # white box: three old commands waiting in the send buffer behind half of one already on the wire
    old = tx.encode(command(tx, cmd_z=0.5))
    with e._lock:
        e._out += old[tx.size // 2:] + old * 3
    assert e.set_tx(land, safety=True)
    with e._lock:
        assert len(e._out) in (0, tx.size // 2) and e.health()["tx_superseded_by_safety"] in (0, 3)
    p.recv_exact(tx.size // 2)                # the half message completes the one on the wire: aligned
    first = p.recv_message(tx)
    assert first[tx.index["land"]] == 1.0
    # not renewed by any loop: still sent well past tx_max_age_s (50 ms)
    time.sleep(0.3)
    later = [p.recv_message(tx) for _ in range(40)]
    assert all(m[tx.index["land"]] == 1.0 for m in later) and e.health()["tx_stale_withheld"] == 0
    p.close()


def test_land_goes_up_at_once_without_waiting_for_a_tick(link, tmp_path):
    v = LinkVehicle("server", "tcpip://127.0.0.1:0", link=link)
    try:
        p = RawPeer.connect(v.port)
        assert v.wait_for(lambda: v.health()["connected"], WAIT_S)
        v.tick()
        assert p.recv_message(v.tx)[v.tx.index["land"]] == 0.0
        _drain(p, v.tx, quiet_s=0.2)             # the tick's command, until it went stale
        v.set_input("land", 1.0)                # no tick after this: the loop could be stuck
        m = p.recv_message(v.tx)
        assert m[v.tx.index["land"]] == 1.0 and m[v.tx.index["fsm_state"]] == W.ST_LANDING
        assert v.health()["commands"]["safety_sent"] == 1
        v.set_input("abort", 1.0)
        m = p.recv_message(v.tx)
        while m[v.tx.index["abort"]] != 1.0:    # a land message already on its way
            m = p.recv_message(v.tx)
        assert m[v.tx.index["fsm_state"]] == W.ST_ABORTED
        p.close()
    finally:
        v.close()


def test_a_command_that_cannot_be_encoded_becomes_an_encodable_land_command(link):
    v = LinkVehicle("server", "tcpip://127.0.0.1:0", link=link)
    try:
        tx = v.tx
        good = command(tx, cmd_x=0.3, cmd_z=0.5, throttle_stick=0.6, mocap_valid=1.0, mocap_x=0.3)
        v._last_tx = good
        # a pose the layout cannot carry: the pose goes up as not tracked, the rest unchanged
        bad_pose = good.copy()
        bad_pose[tx.index["mocap_x"]] = 15.0
        out = v._encodable(bad_pose.copy())
        assert tx.first_bad(out) < 0 and out[tx.index["mocap_valid"]] == 0.0 and math.isnan(out[tx.index["mocap_x"]])
        assert out[tx.index["land"]] == 0.0 and v.health()["commands"]["pose_withheld"] == 1
        # a set-point it cannot carry: the land command, values clamped or the last sent, the station lands
        bad = good.copy()
        bad[tx.index["cmd_x"]] = math.nan
        bad[tx.index["cmd_y"]] = -580.0
        out = v._encodable(bad)
        assert tx.first_bad(out) < 0 and out[tx.index["land"]] == 1.0
        assert out[tx.index["cmd_x"]] == 0.3 and out[tx.index["cmd_y"]] == -10.0
        assert out[tx.index["fsm_state"]] == W.ST_LANDING and v.inp[W.IN_LAND] == 1.0
        c = v.health()["commands"]
        assert c["replaced_by_land"] == 1 and c["refusing"] and "cmd_x = NaN" in c["last_refusal"]
    finally:
        v.close()
