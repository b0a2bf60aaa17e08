"""LinkVehicle's Flight-like surface: telemetry mapped to recording columns, station-owned columns, inputs."""
import math
import time

import numpy as np
import pytest

from backend.link.faultpeer import RawPeer, telemetry
from backend.link.layout import LinkConfig, load_link_config
from backend.link.stream import LinkError
from backend.link.vehicle import LinkVehicle
from sim.config import ConfigError
from sim.flight import LOG_COLUMNS
from sim.guidance import waypoints as W
from sim.readers import read_recording

WAIT_S = 10.0
COL = {n: i for i, n in enumerate(LOG_COLUMNS)}


@pytest.fixture
def vehicle(tmp_path):
    v = LinkVehicle("server", "tcpip://127.0.0.1:0", record_path=tmp_path / "station.csv")
    yield v
    v.close()


def command_until(peer, v, name, value):
    """Read commands until field `name` equals value (the station sends at 200 Hz)."""
    i = v.tx.index[name]
    deadline = time.monotonic() + WAIT_S
    while True:
        cmd = peer.recv_message(v.tx)
        if cmd[i] == value:
            return cmd
        assert time.monotonic() < deadline, f"{name} never became {value}"


def test_telemetry_maps_to_recording_columns(vehicle):
    v = vehicle
    peer = RawPeer.connect(v.port)
    tm = telemetry(v.rx, t=12.5, gyro_x=0.11, acc_z=9.7, mocap_x=0.3, mocap_y=-0.2, mocap_yaw=0.1, sonar=0.16,
                   pwm3=0.06, fsm_state=2.0, cmd_x=0.7, emulated=0.0)
    peer.send(v.rx, tm)
    assert v.wait_for(lambda: v.health()["rx_accepted"] == 1, WAIT_S)
    row = v.tick()
    assert row.shape == (len(LOG_COLUMNS),)
    for name, value in (("gyro_x", 0.11), ("acc_z", 9.7), ("mocap_x", 0.3), ("sonar", 0.16), ("pwm3", 0.06)):
        assert row[COL[name]] == value
    # the station owns time, commands and the state machine: its own, not the vehicle's
    assert row[COL["t"]] == 0.0 and row[COL["fsm_state"]] == W.ST_INIT
    assert row[COL["cmd_x"]] == 0.3 and row[COL["cmd_y"]] == -0.2       # init holds the reported position
    # columns the vehicle does not send are NaN
    for name in ("true_x", "true_p", "est_vx", "est_vz", "true_battery_v"):
        assert name not in v.rx.index and math.isnan(row[COL[name]])
    assert v.tick()[COL["t"]] == pytest.approx(v.dt) and v.t == pytest.approx(2 * v.dt)
    assert v.health()["emulated"] is False
    peer.close()
    v.close()
    rec = read_recording(v.health()["recording"])
    assert rec.meta["source"] == "link" and rec.meta["link_layout"] == "thesis"
    assert rec["rx_t"][0] == 12.5 and rec["rx_fsm_state"][0] == 2.0 and rec["rx_cmd_x"][0] == 0.7
    assert rec["emulated"][0] == 0.0 and rec["tx_cmd_x"][0] == 0.3 and rec["link_connected"][0] == 1.0
    assert {f"tx_{n}" for n in v.tx.names} <= set(rec.names)


def test_inputs_reach_the_command_message(vehicle):
    v = vehicle
    peer = RawPeer.connect(v.port)
    peer.send(v.rx, telemetry(v.rx))
    assert v.wait_for(lambda: v.health()["rx_accepted"] == 1, WAIT_S)
    v.set_input("roll_stick", 0.25)          # any command field of the layout
    v.set_input("guidance", 1.0)
    v.set_input("throttle", 0.6)
    v.tick()
    cmd = command_until(peer, v, "roll_stick", 0.25)
    assert cmd[v.tx.index["mode"]] == 1.0 and cmd[v.tx.index["throttle_stick"]] == 0.6
    assert cmd[v.tx.index["land"]] == 0.0 and cmd[v.tx.index["mocap_valid"]] == 1.0
    with pytest.raises(KeyError, match="unknown input 'warp'.*throttle"):
        v.set_input("warp", 1.0)
    v.set_input("abort", 1.0)
    v.tick()
    assert v.state == W.ST_ABORTED
    command_until(peer, v, "abort", 1.0)
    peer.close()


def test_set_gains_is_a_flagged_no_op_and_waypoints_are_the_stations(vehicle):
    v = vehicle
    assert v.health()["warnings"] == []
    v.set_gains(object())
    assert v.health()["gains_ignored"] == 1 and "no gains" in v.health()["warnings"][0]
    from sim.guidance.waypoints import Waypoint
    v.set_waypoints([Waypoint(0.5, 0.0, 1.0)])
    assert v.wps.shape == (1, 5)


def test_config_mismatch_and_taken_port_fail_clearly(tmp_path, cfg):
    d = load_link_config().model_dump()
    d["qball_to_host"]["message_bytes"] = None
    d["qball_to_host"]["fields"].append({"name": "pwm7", "min": 0.0, "max": 1.0})
    with pytest.raises(ConfigError, match="no rotor 7"):
        LinkVehicle("server", "tcpip://127.0.0.1:0", link=LinkConfig.model_validate(d))
    with LinkVehicle("server", "tcpip://127.0.0.1:0") as a:
        with pytest.raises(LinkError, match=f"cannot listen on tcpip://127.0.0.1:{a.port}"):
            LinkVehicle("server", f"tcpip://127.0.0.1:{a.port}")


def test_a_server_on_localhost_listens_on_loopback_only():
    """tcpip://localhost binds the loopback interface: nothing on the network can become 'the vehicle'."""
    with LinkVehicle("server", "tcpip://localhost:0") as v:
        assert v._endpoint.bound[0] == "127.0.0.1"
        RawPeer.connect(v.port, "127.0.0.1").close()
        assert v.wait_for(lambda: v.health()["connects"] == 1, WAIT_S)


def test_a_client_that_is_not_the_configured_vehicle_is_refused():
    with LinkVehicle("server", "tcpip://127.0.0.1:0", peer="::1") as v:
        assert RawPeer.refused(v.port)
        assert v.wait_for(lambda: v.health()["refused_peers"] == 1, WAIT_S)
        h = v.health()
        assert h["connects"] == 0 and "not the configured vehicle ::1" in h["last_error"]
    with LinkVehicle("server", "tcpip://127.0.0.1:0", peer="127.0.0.1") as v:
        RawPeer.connect(v.port, "127.0.0.1").close()
        assert v.wait_for(lambda: v.health()["connects"] == 1, WAIT_S)
        assert v.health()["refused_peers"] == 0


def test_tick_never_waits_for_the_network(tmp_path):
    """A peer that connects and then never sends: ticks go on (no tick waits on a receive).

    Loopback only.  A tick that blocked on the socket would never return; the ticks run on a thread
    joined with a generous timeout, so the test detects a hang without timing any single tick.
    """
    import threading

    with LinkVehicle("server", "tcpip://127.0.0.1:0") as v:
        peer = RawPeer.connect(v.port)          # connected, silent
        assert v.wait_for(lambda: v.health()["connected"], WAIT_S)
        done = []
        th = threading.Thread(target=lambda: done.extend(v.tick() for _ in range(500)), daemon=True)
        th.start()
        th.join(WAIT_S)
        assert not th.is_alive() and len(done) == 500
        assert done[-1][COL["flag_link_timeout"]] == 1.0          # silent peer: the watchdog says so
        peer.close()

def test_a_setpoint_just_outside_the_zone_goes_up_on_its_edge(tmp_path):
    """A vehicle standing on the flyable zone's edge holds its measured position, Optitrack noise included, as its
    take-off point: 50 um outside, the vehicle's geofence refused it and it never left the floor (two of seven
    runs of tests/test_lab_two_vehicles_e2e.py).  Within the tolerance the set-point goes up on the edge, which
    the geofence takes; farther out it goes as it is, for the vehicle to refuse."""
    from types import SimpleNamespace

    from backend.emulator.onboard import EmulatedQball
    from backend.settings import load_settings

    s = load_settings()
    zone, tol = s.flyable_zone, s.interlocks.zone_edge_tolerance_m
    with LinkVehicle("server", "tcpip://127.0.0.1:0", record_path=tmp_path / "station.csv", zone=zone,
                     zone_edge_m=tol) as v:
        ix, iy, iz = (v.tx.index[n] for n in ("cmd_x", "cmd_y", "cmd_z"))

        def sent(x, y, h):
            v.fo[W.FO_CMD_X], v.fo[W.FO_CMD_Y], v.fo[W.FO_CMD_H] = x, y, h
            c = v._commands(0.0, W.ST_TAKEOFF)
            return c[ix], c[iy], c[iz]

        lo_x, hi_y, top = zone.x_m[0], zone.y_m[1], zone.height_m[1]
        edge = sent(lo_x - 5e-5, hi_y + 0.5 * tol, top + 0.5 * tol)
        assert edge == (lo_x, hi_y, top)
        assert EmulatedQball._in_zone(SimpleNamespace(zone=zone), edge)        # the geofence takes it
        assert v.health()["setpoints_onto_zone_edge"] == 1
        far = sent(lo_x - 2 * tol, 0.0, 0.5)
        assert far == (lo_x - 2 * tol, 0.0, 0.5)                                   # not moved: refused onboard
        assert sent(0.1, -0.2, 0.0) == (0.1, -0.2, 0.0)                           # inside (landing's 0 m) as it is
        assert v.health()["setpoints_onto_zone_edge"] == 1
