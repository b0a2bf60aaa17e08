"""NatNet: the decoder against packets built here byte by byte from the published layout (not by our encoder),
the lab's frame conversion signs, the config's rules, and client <-> emulated Motive on loopback."""
import math
import socket
import struct
import time

import numpy as np
import pytest

from backend.natnet import protocol as P
from backend.natnet.client import NatNetClient
from backend.natnet.config import FrameConversion, FrameSettings, load_natnet_config, parse_address
from backend.natnet.server import NatNetServer
from sim.config import ConfigError, validate
from backend.natnet.config import NatNetConfig


def _rb(rid, pos, quat, err=0.0005, flags=1):
    return struct.pack("<i3f4f", rid, *pos, *quat) + struct.pack("<f", err) + struct.pack("<h", flags)


def _suffix(v4, mid=1000, rec=1500, tx=3000):
    s = struct.pack("<II", 7, 0) + struct.pack("<d", 12.5) + struct.pack("<3Q", mid, rec, tx)
    if v4:
        s += struct.pack("<II", 0, 0)
    return s + struct.pack("<h", 0) + struct.pack("<i", 0)


def frame_v30(bodies):
    """NatNet 3.0: a marker set, a legacy marker, rigid bodies, a skeleton with one bone, a labeled marker,
    a force plate and a device, each section as PacketClient.cpp lays it out (no section sizes)."""
    b = struct.pack("<i", 42)
    b += struct.pack("<i", 1) + b"Qball\0" + struct.pack("<i", 2) + struct.pack("<6f", *range(6))
    b += struct.pack("<i", 1) + struct.pack("<3f", 9, 9, 9)
    b += struct.pack("<i", len(bodies)) + b"".join(bodies)
    b += struct.pack("<i", 1) + struct.pack("<ii", 5, 1) + _rb(77, (1, 1, 1), (0, 0, 0, 1))
    b += struct.pack("<i", 1) + struct.pack("<i3ff", 3, 0.1, 0.2, 0.3, 0.014) + struct.pack("<h", 0) \
        + struct.pack("<f", 0.0001)
    b += struct.pack("<i", 1) + struct.pack("<ii", 1, 2) + struct.pack("<i2f", 2, 1.0, 2.0) + struct.pack("<i", 0)
    b += struct.pack("<i", 1) + struct.pack("<ii", 4, 1) + struct.pack("<i3f", 3, 1.0, 2.0, 3.0)
    return struct.pack("<HH", 7, len(b + _suffix(False))) + b + _suffix(False)


def frame_v41(bodies):
    """NatNet 4.1: every section's count followed by its size in bytes; assets between skeletons and markers."""
    def sec(n, body):
        return struct.pack("<ii", n, len(body)) + body
    b = struct.pack("<i", 43)
    b += sec(1, b"Qball\0" + struct.pack("<i", 1) + struct.pack("<3f", 0, 0, 0))
    b += sec(0, b"")
    b += sec(len(bodies), b"".join(bodies))
    b += sec(0, b"") + sec(1, b"\x01" * 30) + sec(0, b"") + sec(0, b"") + sec(0, b"")
    return struct.pack("<HH", 7, len(b + _suffix(True))) + b + _suffix(True)


def test_frame_30_decodes_rigid_bodies_flags_and_clock_stamps():
    bodies = [_rb(1, (0.5, 1.2, -0.25), (0.0, 0.38268343, 0.0, 0.92387953)), _rb(2, (0, 0, 0), (0, 0, 0, 1), flags=0)]
    msg, payload = P.split_header(frame_v30(bodies))
    f = P.decode_frame(payload, (3, 0))
    assert msg == P.NAT_FRAMEOFDATA and f.frame == 42 and [b.id for b in f.rigid_bodies] == [1, 2]
    b1, b2 = f.rigid_bodies
    assert b1.position == pytest.approx((0.5, 1.2, -0.25)) and b1.quaternion[1] == pytest.approx(0.38268343)
    assert b1.mean_error_m == pytest.approx(0.0005) and b1.tracking_valid and not b2.tracking_valid
    assert (f.stamp_mid_exposure, f.stamp_transmit, f.timestamp_s) == (1000, 3000, 12.5)


def test_frame_41_uses_the_section_sizes():
    f = P.decode_frame(P.split_header(frame_v41([_rb(4, (1, 2, 3), (0, 0, 0, 1))]))[1], (4, 1))
    assert f.frame == 43 and f.rigid_bodies[0].id == 4 and f.rigid_bodies[0].position == (1, 2, 3)
    assert f.stamp_transmit == 3000


@pytest.mark.parametrize("cut", [3, 10, 40, 60])
def test_a_cut_packet_is_an_error_naming_what_was_cut(cut):
    pkt = frame_v30([_rb(1, (0, 0, 0), (0, 0, 0, 1))])
    body = pkt[4:4 + cut]
    with pytest.raises(P.NatNetDecodeError, match="ends inside|does not fit"):
        P.decode_frame(body, (3, 0))


def test_a_count_larger_than_the_packet_is_refused_not_allocated():
    payload = struct.pack("<i", 1) + struct.pack("<ii", 0, 0) + struct.pack("<ii", 0, 0) + struct.pack("<ii", 10 ** 8, 0)
    with pytest.raises(P.NatNetDecodeError, match="rigid body count 100000000 does not fit"):
        P.decode_frame(payload, (4, 1))
    with pytest.raises(P.NatNetDecodeError, match="header says 100 payload bytes"):
        P.split_header(struct.pack("<HH", 7, 100) + b"\0" * 10)


def test_model_definitions_and_server_info():
    rb = b"Qball\0" + struct.pack("<ii", 3, -1) + struct.pack("<3f", 0, 0, 0) + struct.pack("<i", 1) \
        + struct.pack("<3f", 0.1, 0, 0) + struct.pack("<i", 0) + b"M1\0"
    ms = b"Qball\0" + struct.pack("<i", 1) + b"M1\0"
    v40 = struct.pack("<i", 2) + struct.pack("<i", 0) + ms + struct.pack("<i", 1) + rb
    defs = P.decode_model_definitions(v40, (4, 0))
    assert [(b.name, b.id) for b in defs.rigid_bodies] == [("Qball", 3)] and defs.complete
    v41 = struct.pack("<i", 1) + struct.pack("<ii", 1, len(rb)) + rb
    assert P.decode_model_definitions(v41, (4, 1)).rigid_bodies[0].id == 3
    info = b"Motive".ljust(256, b"\0") + bytes([3, 1, 0, 0]) + bytes([4, 1, 0, 0]) + struct.pack("<QH", 10 ** 7, 1511) \
        + bytes([1]) + bytes([239, 255, 42, 99])
    i = P.decode_server_info(info)
    assert (i.name, i.natnet_version, i.clock_hz, i.data_port, i.multicast, i.multicast_group) == \
        ("Motive", (4, 1, 0, 0), 10 ** 7, 1511, True, "239.255.42.99")


def test_our_encoder_writes_what_the_decoder_reads_in_each_version():
    b = P.RigidBodySample(1, (0.25, 0.5, -1.0), (0.0, 0.0, 0.0, 1.0), 0.001, False)
    for v in ((3, 0), (4, 0), (4, 1)):
        f = P.decode_frame(P.split_header(P.encode_frame(P.FrameOfData(9, [b], 1.0, 5, 6, 7), v))[1], v)
        assert f.rigid_bodies[0].position == b.position and not f.rigid_bodies[0].tracking_valid
        assert f.stamp_transmit == 7


# --------------------------------------------------------------------------- frame conversion
@pytest.fixture
def lab():
    return FrameConversion(load_natnet_config().frame)


def test_a_body_moved_along_optitrack_axes_appears_where_the_config_says(lab):
    # the thesis' lab (configs/natnet/default.yaml): Optitrack x East (-y in W), z South (-x in W), y up
    ident = (0.0, 0.0, 0.0, 1.0)
    assert lab.to_w((1.0, 0.0, 0.0), ident)[0] == pytest.approx([0.0, -1.0, 0.0])
    assert lab.to_w((0.0, 0.0, 1.0), ident)[0] == pytest.approx([-1.0, 0.0, 0.0])
    assert lab.to_w((0.0, 0.5, 0.0), ident)[0] == pytest.approx([0.0, 0.0, 0.5])


def test_rotations_about_optitrack_axes_are_the_right_euler_angles(lab):
    a = 0.3
    about = {ax: (*(math.sin(a / 2) * (i == k) for k in range(3)), math.cos(a / 2)) for i, ax in enumerate("xyz")}
    # about Optitrack's up axis: yaw, nose to the left (counter-clockwise seen from above) for a > 0
    assert lab.to_w((0, 0, 0), about["y"])[1] == pytest.approx((0.0, 0.0, a))
    # about its x axis (East = -y in W): a rotation of -a about W y, pitch -a (nose up)
    assert lab.to_w((0, 0, 0), about["x"])[1] == pytest.approx((0.0, -a, 0.0))
    # about its z axis (South = -x in W): roll -a (left side down)
    assert lab.to_w((0, 0, 0), about["z"])[1] == pytest.approx((-a, 0.0, 0.0))


def test_from_w_inverts_to_w(lab):
    rng = np.random.default_rng(3)
    for _ in range(20):
        p = rng.uniform(-2, 2, 3)
        e = (rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-3, 3))
        pw, ew = lab.to_w(*lab.from_w(p, e))
        assert pw == pytest.approx(p) and ew == pytest.approx(e)


def test_a_reflection_or_a_repeated_axis_is_refused_naming_the_field():
    base = load_natnet_config().model_dump()
    for axes, why in ((["+x", "+z", "+y"], "reflection"), (["+x", "+x", "+y"], "each of Motive's axes"),
                      (["x", "-z", "+y"], "a sign and an axis")):
        base["frame"]["w_from_optitrack"] = axes
        with pytest.raises(ConfigError, match=f"frame.w_from_optitrack.*{why}"):
            validate(NatNetConfig, base, "lab.yaml")
    with pytest.raises(ValueError, match="--natnet 'host:x'"):
        parse_address("host:x", 1510, "--natnet")
    assert parse_address("10.0.0.5", 1510, "--natnet") == ("10.0.0.5", 1510)


def test_a_custom_lab_frame():
    # a Z-up lab whose Optitrack x points West: W x = -y, W y = +x, W z = +z, origin 1 m North of W's
    f = FrameConversion(FrameSettings(w_from_optitrack=["-y", "+x", "+z"], origin_in_w_m=[1.0, 0.0, 0.0]))
    assert f.to_w((1.0, 0.0, 0.0), (0, 0, 0, 1))[0] == pytest.approx([1.0, 1.0, 0.0])


# --------------------------------------------------------------------------- loopback
def test_client_finds_a_body_by_name_and_loses_it_when_motive_stops():
    cfg = load_natnet_config()
    server = NatNetServer("127.0.0.1", 0, cfg).start()
    client = NatNetClient("127.0.0.1", cfg, server.port, rigid_body="Qball").start()
    conv = FrameConversion(cfg.frame)
    try:
        pos, quat = conv.from_w((0.3, -0.4, 1.1), (0.0, 0.0, 0.5))
        deadline = time.monotonic() + 20
        k = 0
        while client.latest() is None and time.monotonic() < deadline:
            k += 1
            server.publish(P.FrameOfData(k, [P.RigidBodySample(cfg.emulator.rigid_body_id, pos, quat)]))
            time.sleep(0.01)
        s = client.latest()
        assert s is not None, client.health()
        assert client.body_id == cfg.emulator.rigid_body_id and s.position_w == pytest.approx([0.3, -0.4, 1.1], abs=1e-6)
        assert s.euler[2] == pytest.approx(0.5, abs=1e-6) and client.health()["problem"] == ""
    finally:
        server.close()
    age = client.age_s()
    time.sleep(0.2)
    assert client.age_s() > age            # no frames: the pose only gets older (the reader judges the loss)
    client.close()


def test_an_unknown_body_name_is_reported_with_the_names_motive_has():
    cfg = load_natnet_config()
    c = NatNetClient("127.0.0.1", cfg, 1, rigid_body="Crazyflie")
    c.handle(P.encode_server_info(P.ServerInfo("Motive", (3, 1, 0, 0), (4, 1, 0, 0), 10 ** 7, 1511)), 0.0)
    c.handle(P.encode_model_definitions([P.RigidBodyDescription("Qball", 1)]), 0.0)
    assert c.body_id is None and "'Crazyflie' is not in Motive's model list (have: Qball (1))" in c.health()["problem"]
    c.handle(b"\x07\x00\xff\x00junk", 0.0)
    assert c.decode_errors == 1 and "header says" in c.health()["last_error"]
    c.close()


def test_multicast_frames_reach_a_client_on_the_group():
    cfg = load_natnet_config()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        data_port = s.getsockname()[1]
    cfg = cfg.model_copy(update={"stream": cfg.stream.model_copy(update={"multicast": True, "data_port": data_port,
                                                                          "interface": "127.0.0.1"})})
    try:
        server = NatNetServer("127.0.0.1", 0, cfg).start()
        client = NatNetClient("127.0.0.1", cfg, server.port).start()
    except OSError as e:
        pytest.skip(f"no multicast on this machine's loopback: {e}")
    try:
        deadline = time.monotonic() + 10
        k = 0
        while client.latest() is None and time.monotonic() < deadline:
            k += 1
            server.publish(P.FrameOfData(k, [P.RigidBodySample(1, (0.0, 1.0, 0.0), (0, 0, 0, 1))]))
            time.sleep(0.01)
        if client.latest() is None and server.send_errors:
            pytest.skip("multicast sends fail on this machine")
        assert client.latest() is not None and client.latest().position_w[2] == pytest.approx(1.0)
        assert server.health()["clients"] == 0        # multicast: no unicast client list
    finally:
        client.close()
        server.close()
