"""Several real vehicles in one station, without flying: `qball serve --vehicle-kind qball` with one link per
vehicle (repeated --link, or each settings vehicle's `link:`), the lab's one NatNet stream read as a rigid body
per vehicle, and the errors (one line, naming the flag or the settings field) for what would fly one vehicle's
commands on another."""
import socket
import time

import numpy as np
import pytest
import yaml

from backend.cli import build_parser, main
from backend.commands.serve import build
from backend.natnet import protocol as P
from backend.natnet.client import NatNetClient
from backend.natnet.config import FrameConversion, load_natnet_config
from backend.natnet.server import NatNetJoin, NatNetServer
from sim.config import CONFIG_DIR, read_yaml

from server_fixtures import wait_for


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(tmp_path, capsys, *argv) -> str:
    """The one-line error of `qball serve ARGV` (exit code 2)."""
    assert main(["serve", "--data-dir", str(tmp_path), "--no-view", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    return err


def _settings(tmp_path, vehicles) -> str:
    d = read_yaml(CONFIG_DIR / "server.yaml")
    d.update(data_dir=str(tmp_path / "data"), vehicles=vehicles)
    f = tmp_path / "server.yaml"
    f.write_text(yaml.safe_dump(d))
    return str(f)


def test_counts_that_do_not_fit_name_the_flag(tmp_path, capsys):
    a, b = (f"tcpip://127.0.0.1:{free_port()}" for _ in range(2))
    qb = ("--vehicle-kind", "qball")
    assert "--vehicles 2 with 1 --link" in _serve(tmp_path, capsys, *qb, "--vehicles", "2", "--link", a)
    assert "--vehicles 3: the server settings name 2 vehicles" in _serve(
        tmp_path, capsys, *qb, "--link", a, "--link", b, "--link", "tcpip://127.0.0.1:1")
    assert "3 --link-peer for 2 vehicles" in _serve(tmp_path, capsys, *qb, "--link", a, "--link", b,
                                                    *("--link-peer", "127.0.0.1") * 3)
    assert "1 --natnet-body for 2 vehicles" in _serve(tmp_path, capsys, *qb, "--link", a, "--link", b,
                                                      "--natnet-body", "1")
    err = _serve(tmp_path, capsys, *qb, "--vehicles", "2")
    assert "--vehicle-kind qball needs --link tcpip://HOST:PORT for vehicle qb1" in err and "`link:`" in err
    assert "--link is a real vehicle's" in _serve(tmp_path, capsys, "--link", a)
    assert "--link tcpip:/x" in _serve(tmp_path, capsys, *qb, "--link", a, "--link", "tcpip:/x")


def test_two_vehicles_on_one_link_or_one_rigid_body_are_refused(tmp_path, capsys):
    port = free_port()
    qb = ("--vehicle-kind", "qball")
    err = _serve(tmp_path, capsys, *qb, "--link", f"tcpip://127.0.0.1:{port}", "--link", f"tcpip://localhost:{port}")
    assert f"qb1 and qb2 are both on link port {port}" in err and "--link" in err and "vehicles[].link.uri" in err
    a, b = (f"tcpip://127.0.0.1:{free_port()}" for _ in range(2))
    err = _serve(tmp_path, capsys, *qb, "--link", a, "--link", b, "--natnet-body", "2", "--natnet-body", "2")
    assert "qb1 and qb2 are both rigid body 2" in err and "--natnet-body" in err
    # the first vehicle takes the NatNet config's rigid body (1) when it names none: the second may not
    natnet = f"127.0.0.1:{free_port(socket.SOCK_DGRAM)}"
    err = _serve(tmp_path, capsys, *qb, "--link", a, "--link", b, "--natnet", natnet)
    assert "name each vehicle's rigid body" in err and "qb2 has none" in err and "--natnet-body" in err
    # two clients of one vehicle's address and port: the same vehicle twice
    err = _serve(tmp_path, capsys, *qb, "--link-role", "client", "--link", "tcpip://10.0.0.5:18005",
                 "--link", "tcpip://10.0.0.5:18005")
    assert "both on link tcpip://10.0.0.5:18005" in err
    # the same in the settings file: its field named
    f = _settings(tmp_path, [{"name": "qa", "link": {"uri": "tcpip://0.0.0.0:18005", "peer": "10.0.0.5"}},
                             {"name": "qc", "link": {"uri": "tcpip://127.0.0.1:18005"}}])
    err = _serve(tmp_path, capsys, "--settings", f)
    assert "server.yaml" in err and "field 'vehicles'" in err and "qa and qc are both on link port 18005" in err


def test_a_link_beyond_loopback_without_its_peer_names_the_vehicle(tmp_path, capsys):
    err = _serve(tmp_path, capsys, "--vehicle-kind", "qball", "--link", f"tcpip://127.0.0.1:{free_port()}",
                 "--link", "tcpip://0.0.0.0:0")
    assert "qb2: --link tcpip://0.0.0.0:0 listens beyond loopback" in err and "--link-peer" in err


def test_the_settings_vehicles_carry_their_links_and_rigid_bodies(tmp_path):
    """Each settings vehicle's `link:` and `natnet_body`, the command line's --link-peer over them: two sessions
    of kind qball, each its own link (listening on its own port) and its own feed of the one NatNet client."""
    ports = [free_port(), free_port()]
    f = _settings(tmp_path, [{"name": "alpha", "link": {"uri": f"tcpip://127.0.0.1:{ports[0]}"}, "natnet_body": 3},
                             {"name": "bravo", "link": {"uri": f"tcpip://127.0.0.1:{ports[1]}"},
                              "natnet_body": "Qball4", "start_position_m": [0.0, -1.0, 0.0]}])
    args = build_parser().parse_args(["serve", "--settings", f, "--vehicle-kind", "qball", "--vehicles", "2",
                                      "--link-peer", "127.0.0.1", "--no-view",
                                      "--natnet", f"127.0.0.1:{free_port(socket.SOCK_DGRAM)}"])
    state, _ = build(args)
    try:
        assert list(state.sessions) == ["alpha", "bravo"]
        assert all(s.kind == "qball" and s.tag_recordings for s in state.sessions.values())
        v = {n: s.vehicle for n, s in state.sessions.items()}
        assert [v[n].port for n in v] == ports
        assert [s.link.peer for s in state.settings.vehicles] == ["127.0.0.1", "127.0.0.1"]
        assert [v[n].mocap.body for n in v] == [3, "Qball4"]
        assert v["alpha"].mocap.client is v["bravo"].mocap.client
        assert state.separation is not None               # monitored as a simulated fleet is
    finally:
        for s in state.sessions.values():
            s.vehicle.close()
    assert v["alpha"].mocap.client._closed                  # closed with the last of its vehicles


def test_one_stream_feeds_each_vehicle_its_own_rigid_body():
    """An emulator's Optitrack (NatNetServer) with a second vehicle joined (NatNetJoin, as `qball emulate
    --natnet-join` does): one client reads both bodies, each feed only its own; a second joiner with a body id
    already streamed is refused, and a joined sender's frame of another body is dropped."""
    cfg = load_natnet_config()
    conv = FrameConversion(cfg.frame)
    srv = NatNetServer("127.0.0.1", 0, cfg).start()
    join = NatNetJoin("127.0.0.1", srv.port, cfg, P.RigidBodyDescription("Qball2", 2))
    twin = NatNetJoin("127.0.0.1", srv.port, cfg, P.RigidBodyDescription("Impostor", 1))
    client = NatNetClient("127.0.0.1", cfg, srv.port, 1)
    one, two = client.feed(1), client.feed("Qball2")
    assert one is client.own and client.feed("Qball2") is two
    client.start()
    poses = {1: (1.0, 0.5, 0.8), 2: (-1.0, -0.5, 1.2)}
    try:
        def send(k):
            for body, out in ((1, srv), (2, join), (1, twin)):
                pos, q = conv.from_w(np.array(poses[body if out is not twin else 2]), (0.0, 0.0, 0.0))
                frame = P.FrameOfData(k, [P.RigidBodySample(body, pos, q)])
                out.publish(frame)
        k = 0

        def both():
            nonlocal k
            k += 1
            send(k)
            return one.latest() is not None and two.latest() is not None and k > 20
        wait_for(both, timeout=20, period=0.01)
        time.sleep(0.1)
        assert two.body_id == 2 and one.body_id == 1
        assert one.latest().position_w == pytest.approx(poses[1], abs=1e-6)     # the impostor's frames never passed
        assert two.latest().position_w == pytest.approx(poses[2], abs=1e-6)
        assert {s.frame for s in one.drain()} <= set(range(1, k + 1))
        h = srv.health()
        assert h["rigid_bodies"] == {1: "Qball", 2: "Qball2"} and h["frames_passed"] > 0
        assert h["join_refused"] >= 1 and "already streamed" in h["last_join_refused"]
        assert join.health()["accepted"] and not twin.health()["accepted"] and twin.frames_sent == 0
        assert one.health()["bodies_read"] == 2 and two.health()["problem"] == ""
        # a joined sender's frame of a body not its own: dropped, counted
        refused = srv.join_refused
        pos, q = conv.from_w(np.array(poses[1]), (0.0, 0.0, 0.0))
        join._sendto(P.encode_frame(P.FrameOfData(999, [P.RigidBodySample(1, pos, q)]), join.version))
        wait_for(lambda: srv.join_refused > refused, timeout=10)
        assert "joined as 2" in srv.last_join_refused
        one.close()
        assert not client._closed                 # bravo still reads its body
        two.close()
        assert client._closed
    finally:
        client.close()
        for s in (srv, join, twin):
            s.close()


def test_emulate_natnet_body_options(capsys):
    assert main(["emulate", "--listen", "tcpip://127.0.0.1:0", "--natnet-out", "127.0.0.1:0", "--natnet-join",
                 "127.0.0.1:1510", "--duration", "1"]) == 2
    assert "--natnet-out and --natnet-join" in capsys.readouterr().err
    assert main(["emulate", "--listen", "tcpip://127.0.0.1:0", "--natnet-body-id", "2", "--duration", "1"]) == 2
    assert "name the rigid body of --natnet-out or --natnet-join" in capsys.readouterr().err
    assert main(["emulate", "--listen", "tcpip://127.0.0.1:0", "--natnet-join", "127.0.0.1:0", "--duration", "1"]) == 2
    assert "--natnet-join 127.0.0.1:0: name the port" in capsys.readouterr().err
