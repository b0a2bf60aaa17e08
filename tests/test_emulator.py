"""The emulated Qball: command mapping, telemetry, its own link failsafe, and the `qball emulate` command."""
import json
import math
import signal
import subprocess
import sys
import threading

import pytest

from backend.cli import main
from backend.emulator.onboard import EmulatedQball
from backend.emulator.runner import Emulator
from backend.link.faultpeer import Feeder, RawPeer
from backend.link.layout import LinkConfig, load_link_config
from sim.config import ConfigError
from sim.flight import LOG_COLUMNS
from sim.guidance import waypoints as W

from conftest import command

WAIT_S = 15.0
COL = {n: i for i, n in enumerate(LOG_COLUMNS)}


@pytest.fixture(scope="module")
def link():
    return load_link_config()


def test_throttle_reaches_the_vehicle_only_when_the_station_flies(link):
    q = EmulatedQball(link, seed=3)
    c = q.commands
    q.apply(command(c, throttle_stick=0.6, fsm_state=W.ST_INIT))
    assert q.flight.inp[W.IN_THROTTLE] == 0.0
    q.apply(command(c, throttle_stick=0.6, fsm_state=W.ST_TAKEOFF, cmd_x=0.1, cmd_y=0.2, cmd_z=0.5, cmd_yaw=0.3,
                    land=1.0, mode=1.0, cmd_vx=0.4))
    f = q.flight
    assert f.inp[W.IN_THROTTLE] == 0.6 and f.inp[W.IN_LAND] == 1.0 and f.inp[W.IN_GUIDANCE] == 1.0
    assert list(f.wps[0, :4]) == [0.1, 0.2, 0.5, 0.3]                      # take-off climbs to cmd_z
    assert list(f.inp[W.IN_REF:W.IN_REF + 4]) == [0.1, 0.2, 0.5, 0.4]      # reference x, y, z, vx
    q.set_link_ok(False)
    assert f.inp[W.IN_LINK_TIMEOUT] == 1.0


def test_telemetry_says_emulated_and_plays_the_optitrack(link):
    q = EmulatedQball(link, seed=3, start_position=(0.4, -0.3, 0.0))
    row = q.step()
    tm = q.telemetry(row)
    t = q.telemetry_codec
    assert tm[t.index["emulated"]] == 1.0 and q.telemetry_codec.first_bad(tm) == -1
    assert tm[t.index["mocap_x"]] == row[COL["mocap_x"]]
    assert tm[t.index["mocap_x"]] == pytest.approx(0.4, abs=0.01)


def test_a_telemetry_field_the_emulator_cannot_produce_fails_at_load(link):
    d = link.model_dump()
    d["qball_to_host"]["message_bytes"] = None
    d["qball_to_host"]["fields"].append({"name": "motor_temp", "min": 0.0, "max": 100.0})
    with pytest.raises(ConfigError, match="cannot produce telemetry field.*motor_temp"):
        EmulatedQball(LinkConfig.model_validate(d))
    d["qball_to_host"]["fields"][-1]["nan_ok"] = True          # allowed as "missing"
    q = EmulatedQball(LinkConfig.model_validate(d))
    assert math.isnan(q.telemetry(q.step())[-1])


@pytest.mark.slow
def test_emulator_lands_by_itself_when_the_station_goes_silent(link, tmp_path):
    # 2x real time; the onboard watchdog is 0.5 s of flight time (250 ms of wall time) so a loaded
    # machine stalling this process does not cut the take-off short
    k = 2.0
    patient = link.model_copy(update={"timing": link.timing.model_copy(update={"watchdog_s": 0.5})})
    emu = Emulator("server", "tcpip://127.0.0.1:0", patient, seed=2, rate_factor=k, record_path=tmp_path / "emu.csv")
    emu.start()
    stop = threading.Event()
    th = threading.Thread(target=emu.run, kwargs={"stop": stop}, daemon=True)
    th.start()
    try:
        station = RawPeer.connect(emu.port)
        tm = station.recv_message(emu.onboard.telemetry_codec)
        assert tm[emu.onboard.telemetry_codec.index["emulated"]] == 1.0
        c = emu.onboard.commands
        cmd = command(c, throttle_stick=0.6, fsm_state=W.ST_TAKEOFF, cmd_z=0.5, mocap_valid=1.0)
        feeder = Feeder(station, c, make=lambda _: cmd).start()
        f = emu.onboard.flight
        assert emu.endpoint.wait_for(lambda: f.state == W.ST_TAKEOFF and f.x[2] > 0.1, WAIT_S)
        feeder.stop()                                   # the station falls silent
        assert emu.endpoint.wait_for(lambda: f.state == W.ST_LANDING, WAIT_S)
        assert f.fm[W.FM_LAND_REASON] == W.LAND_LINK_TIMEOUT and emu.watchdog.lost_events == 1
        # a second station is refused while the first is connected
        assert RawPeer.refused(emu.port) or emu.endpoint.health()["idle_disconnects"] == 1
        station.close()
    finally:
        stop.set()
        th.join(10)
        emu.close()
    s = emu.summary()
    assert s["state"] in (W.ST_LANDING, W.ST_LANDED) and s["link"]["rx_accepted"] > 0


def test_cli_rejects_a_bad_uri_in_one_line(capsys):
    assert main(["emulate", "--connect", "tcpip://localhost"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--connect" in err and "missing ':PORT'" in err
    assert main(["emulate", "--listen", "tcpip://127.0.0.1:0", "--rate-factor", "0"]) == 2


def test_cli_runs_for_a_duration_and_reports(capsys):
    assert main(["emulate", "--listen", "tcpip://127.0.0.1:0", "--duration", "0.5", "--rate-factor", "4",
                 "--status-every", "0"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert lines[0]["event"] == "started" and lines[0]["emulated"] and lines[0]["port"] > 0
    assert lines[-1]["event"] == "stopped" and lines[-1]["ticks"] == 100


@pytest.mark.e2e
def test_ctrl_c_stops_cleanly():
    p = subprocess.Popen([sys.executable, "-m", "backend.cli", "emulate", "--listen", "tcpip://127.0.0.1:0",
                          "--status-every", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        started = json.loads(p.stdout.readline())
        assert started["event"] == "started"
        peer = RawPeer.connect(started["port"])
        peer.recv_exact(8)                            # it is really listening, ticking and sending
        peer.close()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=WAIT_S)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    stopped = json.loads(out.splitlines()[-1])
    assert stopped["event"] == "stopped" and stopped["ticks"] > 0 and "Traceback" not in err


def test_a_set_point_outside_the_flyable_zone_is_not_flown(link):
    from backend.settings import load_settings
    zone = load_settings().flyable_zone
    q = EmulatedQball(link, seed=3, zone=zone)
    c = q.commands
    q.apply(command(c, throttle_stick=0.6, fsm_state=W.ST_TAKEOFF, cmd_x=0.5, cmd_y=0.2, cmd_z=0.8))
    assert list(q.flight.wps[0, :3]) == [0.5, 0.2, 0.8]
    for bad in ({"cmd_x": 9.0}, {"cmd_y": -3.0}, {"cmd_z": 9.0}):
        q.apply(command(c, **{"throttle_stick": 0.6, "fsm_state": W.ST_GOTO, "cmd_x": 0.5, "cmd_y": 0.2, "cmd_z": 0.8,
                              "land": 1.0, **bad}))
        assert list(q.flight.wps[0, :3]) == [0.5, 0.2, 0.8]          # still the last set-point inside
        assert q.flight.inp[W.IN_LAND] == 1.0                         # land still gets through
    assert q.commands_outside_zone == 3
    # landing commands 0 m, below the zone's floor: that is meant, and flown
    q.apply(command(c, throttle_stick=0.6, fsm_state=W.ST_LANDING, cmd_x=0.5, cmd_y=0.2, cmd_z=0.0))
    assert q.flight.wps[0, 2] == 0.0 and q.commands_outside_zone == 3


def test_cli_refuses_a_start_outside_the_zone(capsys):
    from backend.cli import main
    assert main(["emulate", "--listen", "tcpip://127.0.0.1:0", "--start", "9", "0", "0"]) == 2
    assert "outside the flyable zone" in capsys.readouterr().err
