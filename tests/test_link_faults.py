"""The ground station's link under every fault of link.md, injected by a raw test peer over loopback.

Each test: the station (a `LinkVehicle`) survives, reports the fault in its
counters/flags, and its recording stays readable with every row before the
fault present.  Waits are event-driven (`wait_for` on the link's state, with
generous deadlines).  Where a test needs the link to stay up while it works
(bursts, a pause shorter than the watchdog), it uses a 3 s watchdog instead of
the default 200 ms, so a loaded machine stalling the test process for a while
cannot fake a link loss; the default is kept wherever the loss is the point.
"""
import math
import time

import numpy as np
import pytest

from backend.link.faultpeer import Feeder, RawPeer, RawServer, free_port, telemetry
from backend.link.layout import Codec, load_link_config
from backend.link.vehicle import LinkVehicle
from sim.flight import LOG_COLUMNS
from sim.guidance import waypoints as W
from sim.mission import load_waypoint_mission
from sim.readers import read_recording

WAIT_S = 10.0          # deadline of every wait: far beyond what loopback needs
COL = {n: i for i, n in enumerate(LOG_COLUMNS)}


@pytest.fixture(scope="module")
def link():
    return load_link_config()


@pytest.fixture(scope="module")
def patient_link(link):
    """The default link with a 3 s watchdog (see the module doc); a silent peer is kept 8 s, not 1 s."""
    return link.model_copy(update={"timing": link.timing.model_copy(update={"watchdog_s": 3.0,
                                                                             "peer_idle_timeout_s": 8.0})})


@pytest.fixture
def station(tmp_path, link):
    made = []

    def make(role="server", uri="tcpip://127.0.0.1:0", **kw):
        kw.setdefault("waypoints", load_waypoint_mission("scenario1").waypoint_list())
        v = LinkVehicle(role, uri, link=kw.pop("link", link), record_path=tmp_path / f"station{len(made)}.csv", **kw)
        made.append(v)
        return v
    yield make
    for v in made:
        v.close()


def connect_peer(v):
    p = RawPeer.connect(v.port)
    assert v.wait_for(lambda: v.health()["connected"], WAIT_S)
    return p


def take_off(v, feeder_peer):
    """Feed telemetry and tick the station past its 3 s init with the throttle up: state take-off."""
    f = Feeder(feeder_peer, v.rx).start()
    assert v.wait_for(lambda: v.health()["rx_accepted"] > 0, WAIT_S)
    v.set_input("throttle", 0.6)
    deadline = time.monotonic() + WAIT_S
    while v.state == W.ST_INIT:              # past the 3 s init, it waits for a fresh link to take off
        assert time.monotonic() < deadline
        v.tick()
        if v.t > 3.0:
            time.sleep(0.001)
    assert v.state == W.ST_TAKEOFF
    return f


def test_refused_connection_backs_off_never_blocks_then_connects(station):
    port = free_port()
    v = station("client", f"tcpip://127.0.0.1:{port}")
    # ticks go on while the connection is refused: the connect attempts run on the I/O thread
    ticks = 0
    deadline = time.monotonic() + WAIT_S
    while v.health()["connect_failures"] < 3 and time.monotonic() < deadline:
        v.tick()
        ticks += 1
        time.sleep(0.001)
    h = v.health()
    assert h["connect_failures"] >= 3 and not h["connected"]
    assert "refused" in h["last_error"].lower()
    assert h["backoff_s"] > load_link_config().timing.backoff_initial_s      # it backs off
    assert ticks >= 3
    row = v.tick()
    assert row[COL["flag_link_timeout"]] == 1.0 and math.isnan(row[COL["pwm1"]])
    # the vehicle appears: the station connects on its next attempt (backoff capped at 2 s)
    srv = RawServer(port=port)
    try:
        peer = srv.accept()
        assert v.wait_for(lambda: v.health()["connected"], WAIT_S)
        peer.send(v.rx, telemetry(v.rx, t=1.0, sonar=0.2))
        assert v.wait_for(lambda: v.health()["rx_accepted"] == 1, WAIT_S)
        row = v.tick()
        assert row[COL["sonar"]] == 0.2 and row[COL["flag_link_timeout"]] == 0.0
        cmd = peer.recv_message(v.tx)            # and the commands flow the other way
        assert cmd[v.tx.index["fsm_state"]] == W.ST_INIT
        peer.close()
    finally:
        srv.close()


def test_connection_lost_mid_message_then_reconnect(station):
    v = station()
    p = connect_peer(v)
    for k in range(5):
        p.send(v.rx, telemetry(v.rx, t=0.1 * (k + 1)))
        assert v.wait_for(lambda: v.health()["rx_accepted"] == k + 1, WAIT_S)
        v.tick()
    p.send_raw(v.rx.encode(telemetry(v.rx, t=9.0))[: v.rx.size // 2])
    p.reset()                                   # lost, mid-message
    assert v.wait_for(lambda: v.health()["disconnects"] == 1, WAIT_S)
    h = v.health()
    assert h["rx_partial_dropped"] == 1 and h["rx_bytes_dropped"] == v.rx.size // 2 and h["rx_accepted"] == 5
    assert "incomplete" in h["last_error"]
    v.tick()
    p2 = connect_peer(v)                        # the vehicle reconnects
    p2.send(v.rx, telemetry(v.rx, t=2.0))
    assert v.wait_for(lambda: v.health()["rx_accepted"] == 6, WAIT_S)
    v.tick()
    assert v.health()["reconnects"] == 1
    p2.close()
    v.close()
    rec = read_recording(v.health()["recording"])
    assert len(rec) == 7
    assert list(rec["rx_t"][:5]) == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5])    # nothing before the fault lost
    assert rec["rx_t"][-1] == 2.0 and 9.0 not in rec["rx_t"]                      # the torn message never decoded


def test_half_message_then_silence_lands_and_frees_the_server(station):
    v = station()
    p = connect_peer(v)
    feeder = take_off(v, p)
    feeder.stop()
    p.send_raw(v.rx.encode(telemetry(v.rx))[:100])   # half a message, then nothing
    assert v.wait_for(lambda: not v.health()["link_ok"], WAIT_S)
    row = v.tick()
    assert v.state == W.ST_LANDING and v.fm[W.FM_LAND_REASON] == W.LAND_LINK_TIMEOUT
    assert row[COL["flag_link_timeout"]] == 1.0 and row[COL["land_reason"]] == W.LAND_LINK_TIMEOUT
    # the commands now say land (what the vehicle reads once the link is back)
    land = v.tx.index["land"]
    deadline = time.monotonic() + WAIT_S
    while p.recv_message(v.tx)[land] != 1.0:
        assert time.monotonic() < deadline
    # the silent peer is dropped after peer_idle_timeout_s, its half message discarded
    assert v.wait_for(lambda: v.health()["idle_disconnects"] == 1, WAIT_S)
    h = v.health()
    assert h["rx_partial_dropped"] == 1 and h["link_lost_events"] == 1 and not h["connected"]
    p2 = connect_peer(v)                            # and a vehicle can connect again
    p2.close()
    v.close()
    rec = read_recording(h["recording"])
    st = rec["fsm_state"]
    assert len(rec) == h["ticks"] and list(np.unique(st)) == [W.ST_INIT, W.ST_TAKEOFF, W.ST_LANDING]


@pytest.mark.slow
def test_late_bursty_and_fast_messages(station, patient_link):
    v = station(link=patient_link)
    p = connect_peer(v)
    # bursts of 10 back-to-back messages every 50 ms (200 Hz on average); the station ticks at 200 Hz
    f = Feeder(p, v.rx, rate_hz=200.0, burst=10).start()
    assert v.wait_for(lambda: v.health()["rx_accepted"] > 0, WAIT_S)
    for _ in range(100):
        v.tick()
        time.sleep(0.005)
    k = f.stop()
    h = v.health()
    assert h["link_lost_events"] == 0 and h["rx_rejected"] == 0 and h["rx_superseded"] > 0
    # late: a gap longer than the watchdog is a link loss, and the link recovers after it
    assert v.wait_for(lambda: not v.health()["link_ok"], WAIT_S)
    assert v.tick()[COL["flag_link_timeout"]] == 1.0
    # faster than expected: 2 kHz for a while; the station takes the newest, nothing is rejected
    f = Feeder(p, v.rx, rate_hz=2000.0, start_k=k).start()
    assert v.wait_for(lambda: v.health()["rx_accepted"] > 500, WAIT_S)
    f.stop()
    assert v.tick()[COL["flag_link_timeout"]] == 0.0
    h = v.health()
    assert h["link_lost_events"] == 1 and h["rx_rejected"] == 0 and not h["layout_mismatch"]
    # the receiving thread may still hold the last messages sent: wait until it has read them all
    assert v.wait_for(lambda: v.health()["rx_messages"] == f.k, WAIT_S)
    h = v.health()
    assert h["rx_accepted"] == h["rx_messages"] == f.k


def test_nan_and_absurd_values_are_rejected_counted_never_flown(station):
    v = station()
    p = connect_peer(v)
    bad = {10: {"pwm1": math.nan}, 20: {"sonar": 1e9}, 30: {"acc_x": math.inf}, 40: {"mocap_x": 55.0}}

    def make(k):
        return telemetry(v.rx, t=k * 0.005, **{"sonar": 0.15 + 0.001 * k, **bad.get(k, {})})
    for k in range(60):
        p.send(v.rx, make(k))
        assert v.wait_for(lambda: v.health()["rx_messages"] == k + 1, WAIT_S)
        v.tick()
    h = v.health()
    assert h["rx_rejected"] == 4 and h["rx_accepted"] == 56
    assert h["rejected_fields"] == {"pwm1": 1, "sonar": 1, "acc_x": 1, "mocap_x": 1}
    assert "mocap_x = 55.0" in h["last_reject"] and not h["layout_mismatch"]
    v.close()
    rec = read_recording(h["recording"])
    assert len(rec) == 60 and np.isfinite(rec["pwm1"]).all() and rec["sonar"].max() < 7.0
    assert np.abs(rec["mocap_x"]).max() < 10.0 and np.isfinite(rec["acc_x"]).all()
    kept = [k for k in range(60) if k not in bad]
    assert sorted(set(rec["rx_t"])) == pytest.approx([k * 0.005 for k in kept])


def test_second_client_is_refused_while_one_is_connected(station):
    v = station()
    a = connect_peer(v)
    f = Feeder(a, v.rx).start()
    assert v.wait_for(lambda: v.health()["rx_accepted"] > 0, WAIT_S)
    assert RawPeer.refused(v.port)
    assert v.wait_for(lambda: v.health()["refused_clients"] == 1, WAIT_S)
    n = v.health()["rx_accepted"]
    assert v.wait_for(lambda: v.health()["rx_accepted"] > n + 10, WAIT_S)   # the first one flies on
    f.stop()
    h = v.health()
    assert h["connected"] and h["disconnects"] == 0 and "refused a second client" in h["last_error"]
    assert any("refused a second client" in e for e in h["events"])
    a.close()


def test_big_endian_when_both_ends_say_so(station):
    v = station(byte_order="big")
    p = connect_peer(v)
    big = v.rx
    assert big.dtype.byteorder == ">"
    p.send(big, telemetry(big, t=0.5, sonar=0.42))
    assert v.wait_for(lambda: v.health()["rx_accepted"] == 1, WAIT_S)
    v.set_input("throttle", 0.3)
    assert v.tick()[COL["sonar"]] == 0.42
    raw = p.recv_exact(v.tx.size)
    deadline = time.monotonic() + WAIT_S
    while v.tx.decode(raw)[v.tx.index["throttle_stick"]] != 0.3:
        assert time.monotonic() < deadline
        raw = p.recv_exact(v.tx.size)
    assert raw[:8] == np.array([0.3], ">f8").tobytes()          # big-endian on the wire
    assert np.frombuffer(raw, "<f8")[0] != 0.3
    p.close()


def test_wrong_byte_order_is_reported_as_layout_mismatch(station):
    v = station()                                 # little-endian; the peer sends big-endian
    p = connect_peer(v)
    big = Codec(v.link.qball_to_host, "big")
    f = Feeder(p, v.rx, encode=big.encode).start()
    assert v.wait_for(lambda: v.health()["layout_mismatch"], WAIT_S)
    f.stop()
    h = v.health()
    assert h["rx_accepted"] == 0 and "byte order" in h["mismatch_reason"]
    assert not h["link_ok"] and v.tick()[COL["flag_link_timeout"]] == 1.0
    p.close()


def test_message_size_mismatch_is_detected_and_reported(station):
    v = station()
    p = connect_peer(v)
    n = v.rx.n
    # the peer's model sends one field more than the layout: 8 (n + 1) bytes per message, all plausible
    f = Feeder(p, v.rx, make=lambda k: np.append(telemetry(v.rx, t=0.005 * k), 0.0),
               encode=lambda x: np.asarray(x, "<f8").tobytes()).start()
    assert v.wait_for(lambda: v.health()["layout_mismatch"], WAIT_S)
    f.stop()
    h = v.health()
    assert "layout mismatch" in h["mismatch_reason"] and "layout mismatch" in h["last_error"]
    assert f"{8 * n} bytes" in h["mismatch_reason"]
    assert h["rx_accepted"] <= load_link_config().timing.mismatch_window
    assert v.wait_for(lambda: not v.health()["link_ok"], WAIT_S)   # nothing more is flown on
    assert v.tick()[COL["flag_link_timeout"]] == 1.0
    p.close()


def test_optitrack_loss_lands_but_a_pause_in_telemetry_does_not(station, patient_link):
    v = station(link=patient_link)
    p = connect_peer(v)
    f = take_off(v, p)
    k = f.stop()
    for _ in range(150):                 # 0.75 s of station time without telemetry, inside the watchdog
        v.tick()
    assert v.state == W.ST_TAKEOFF
    # the vehicle reports the trackable lost for 0.6 s of its own time (> mocap_timeout_s 0.5 s)
    lost = Feeder(p, v.rx, make=lambda j: telemetry(v.rx, t=(k + j) * 0.005, flag_mocap_lost=1.0, mocap_x=math.nan,
                                                     mocap_y=math.nan, mocap_yaw=math.nan)).start()
    assert v.wait_for(lambda: lost.k > 130, WAIT_S)
    lost.stop()
    assert v.wait_for(lambda: v.health()["rx_accepted"] >= k + lost.k, WAIT_S)
    v.tick()
    assert v.state == W.ST_LANDING and v.fm[W.FM_LAND_REASON] == W.LAND_MOCAP_LOST
    p.close()


def test_size_mismatch_is_caught_even_when_every_value_is_plausible(station, link):
    """With no limits at all, the stream's rhythm still gives it away: it keeps pausing mid-message."""
    d = link.model_dump()
    for f in d["qball_to_host"]["fields"]:
        f["min"] = f["max"] = None
    d["qball_to_host"]["message_bytes"] = None
    wide_open = type(link).model_validate(d)
    v = station(link=wide_open)
    p = connect_peer(v)
    f = Feeder(p, v.rx, make=lambda k: np.append(telemetry(v.rx, t=0.005 * k), 0.0),
               encode=lambda x: np.asarray(x, "<f8").tobytes()).start()
    assert v.wait_for(lambda: v.health()["layout_mismatch"], WAIT_S)
    f.stop()
    h = v.health()
    assert "keeps pausing with part of a message pending" in h["mismatch_reason"]
    assert f"message size is not {v.rx.size} bytes" in h["mismatch_reason"]
    p.close()


def test_a_failing_sensor_is_rejected_alone_never_a_layout_mismatch(station):
    """Twenty NaN sonar readings among forty messages: those twenty are rejected, the link stays usable."""
    v = station()
    p = connect_peer(v)
    for k in range(80):
        p.send(v.rx, telemetry(v.rx, t=k * 0.005, sonar=math.nan if k % 2 == 0 and k < 40 else 0.2))
        assert v.wait_for(lambda: v.health()["rx_messages"] == k + 1, WAIT_S)
    h = v.health()
    assert not h["layout_mismatch"] and h["rejected_fields"] == {"sonar": 20}
    assert h["rx_accepted"] == 60 and h["layout_mismatches"] == 0
    p.close()


def test_a_layout_mismatch_clears_itself_when_valid_traffic_resumes(station, link):
    v = station()
    p = connect_peer(v)
    big = Codec(v.link.qball_to_host, "big")
    window = link.timing.mismatch_window
    k = 0
    while not v.health()["layout_mismatch"]:
        assert k < 10 * window
        p.send_raw(big.encode(telemetry(v.rx, t=k * 0.005)))
        k += 1
        assert v.wait_for(lambda: v.health()["rx_messages"] == k, WAIT_S)
    assert v.health()["rx_accepted"] == 0
    for j in range(window + 5):            # the peer is fixed: plausible, aligned messages again
        p.send(v.rx, telemetry(v.rx, t=(k + j) * 0.005, sonar=0.3))
        assert v.wait_for(lambda: v.health()["rx_messages"] == k + j + 1, WAIT_S)
    h = v.health()
    assert not h["layout_mismatch"] and h["mismatch_cleared"] == 1
    # the few plausible messages in a row that proved it (a verdict on values), then every message after
    assert h["rx_accepted"] == window + 5 - link.timing.mismatch_clear_messages + 1
    assert v.tick()[COL["sonar"]] == 0.3
    assert any("layout mismatch cleared" in e for e in h["events"])
    p.close()


def test_a_short_glitch_in_two_fields_rejects_only_the_messages_it_touched(station, link):
    """100 ms (20 messages) of two sensors failing at once (NaN sonar, an absurd acceleration): those 20 are
    rejected, no layout mismatch is declared, and the first good message after is flown on at once, so the
    watchdog sees 100 ms without valid telemetry, not an outage of its own making (issue 21: it was 295 ms)."""
    v = station()
    p = connect_peer(v)
    for k in range(120):
        glitch = 40 <= k < 60
        p.send(v.rx, telemetry(v.rx, t=k * 0.005, sonar=math.nan if glitch else 0.2,
                               acc_z=1.0e6 if glitch else -9.81))
        assert v.wait_for(lambda: v.health()["rx_messages"] == k + 1, WAIT_S)
        if k == 60:
            seq, values, _ = v._endpoint.latest()
            assert values[v.rx.index["t"]] == pytest.approx(60 * 0.005)       # the first one after the glitch
    h = v.health()
    assert not h["layout_mismatch"] and h["layout_mismatches"] == 0
    assert h["rx_rejected"] == 20 and h["rx_accepted"] == 100
    assert h["rejected_fields"] == {"acc_z": 20}            # (the first implausible field of each is named)
    p.close()
