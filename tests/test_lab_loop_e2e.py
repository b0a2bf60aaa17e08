"""The lab loop on loopback: `qball emulate --natnet-out` (the vehicle and the lab's Optitrack) -> NatNet ->
the ground station (LinkVehicle with its NatNet client) -> QuaRC stream -> the emulated Qball, which has no
tracker of its own and flies on the pose the station sends up, as the real one does.

Scenario 1 in real time (as the lab flies it: a loaded test machine stalls a loop by wall seconds, which at
k x real time would be k times as long in flight time), flown until the
station's state machine hovers at the last waypoint (the mission's 55 s, plus up to 30 s if a loaded machine
stretched it), judged as the
thesis judges its flight: maximum cross-track error of the Optitrack ground track from the commanded path
(sim/scenario.py mission_metrics), at most 0.1 m (the thesis' real flight: about 0.1 m).  The watchdog is
raised to 5 s of flight time and the station's motion-capture timeout to 2 s (0.5 s) so a loaded machine
(a starved thread) does not fake a loss; the vehicle keeps its own 0.5 s.
"""
import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest

from backend import deadlines
from backend.link.pacing import PacedLoop
from backend.settings import load_settings
from backend.link.vehicle import LinkVehicle
from backend.natnet.client import NatNetClient
from backend.natnet.config import load_natnet_config
from sim.guidance import waypoints as W
from sim.mission import FLY_THROTTLE, load_waypoint_mission
from sim.readers import read_recording
from sim.scenario import mission_metrics

from conftest import link_layout_file

pytestmark = [pytest.mark.e2e, pytest.mark.slow]
RATE_FACTOR = 1.0
EXTRA_S = 30.0
WAIT_S = 60.0


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lab")
    layout = link_layout_file(tmp / "link.yaml", watchdog_s=5.0, loop_max_lag_s=2.0)
    mission = load_waypoint_mission("scenario1")
    natnet_port = free_udp_port()
    mocap = NatNetClient("127.0.0.1", load_natnet_config(), natnet_port)
    fsm = W.load_fsm_config().model_copy(update={"mocap_timeout_s": 2.0})
    v = LinkVehicle("server", "tcpip://127.0.0.1:0", link=layout, waypoints=mission.waypoint_list(), fsm=fsm,
                    rate_factor=RATE_FACTOR, record_path=tmp / "station.csv", mocap=mocap)
    mocap.start()
    emu = subprocess.Popen([sys.executable, "-m", "backend.cli", "emulate", "--connect",
                            f"tcpip://127.0.0.1:{v.port}", "--layout", str(layout), "--seed", "1",
                            "--rate-factor", str(RATE_FACTOR), "--record", str(tmp / "emulator.csv"),
                            "--natnet-out", f"127.0.0.1:{natnet_port}", "--status-every", "0"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert v.wait_for(lambda: v.health()["rx_accepted"] > 0 and v.health()["mocap"]["tracked"], WAIT_S), \
            v.health()
        loop = PacedLoop(v.dt / RATE_FACTOR, v.link.timing.loop_max_lag_s)
        last = len(mission.waypoints) - 1
        # this thread is the station's loop: real-time where permitted, as `qball serve` runs it
        # (backend/deadlines.py), so a loaded machine delays its ticks no more than the station's
        deadlines.raise_priority(load_settings().loop_realtime_priority)
        try:
            for k in range(int(round((mission.duration_s + EXTRA_S) / v.dt))):
                loop.begin()
                v.set_input("throttle", FLY_THROTTLE if k * v.dt >= mission.throttle_up_s else 0.0)
                v.tick()
                loop.end()
                if v.state == W.ST_CONT_HOVER and v.fm[W.FM_WP] == last:
                    break
        finally:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        health = v.health()
    finally:
        emu.send_signal(subprocess.signal.SIGINT)
        out, err = emu.communicate(timeout=WAIT_S)
        v.close()
    return {"health": health, "mission": mission, "station": read_recording(tmp / "station.csv"),
            "vehicle": read_recording(tmp / "emulator.csv"), "emulator": json.loads(out.splitlines()[-1]),
            "err": err}


def test_scenario1_flies_on_the_stations_optitrack(flown):
    st, veh = flown["station"], flown["vehicle"]
    metrics = mission_metrics(flown["mission"], st)
    print(json.dumps({k: metrics[k] for k in ("max_cross_track_error_m", "rms_cross_track_error_m",
                                               "all_steps_settled")}))
    assert metrics["max_cross_track_error_m"] <= 0.1, metrics
    # the whole mission: every waypoint reached, then hovering at the last one (W: -1, -1, 0.5)
    assert st["wp_index"].max() == 2 and st["fsm_state"][-1] == W.ST_CONT_HOVER
    assert np.hypot(veh["true_x"][-1] + 1.0, veh["true_y"][-1] + 1.0) < 0.1


def test_the_vehicle_flew_on_the_pose_the_station_sent(flown):
    st, veh = flown["station"], flown["vehicle"]
    # the emulator's onboard mocap is what arrived in the commands (rx_mocap_x), not its own tracker
    flown_on = (veh["fsm_state"] >= 1) & np.isfinite(veh["mocap_x"])      # (NaN: a pose held too long)
    assert flown_on.any()
    assert np.array_equal(veh["mocap_x"][flown_on], veh["rx_mocap_x"][flown_on])
    # and the station's measurement (NatNet, converted to W) follows the vehicle's true position
    sel = np.isfinite(st["mocap_x"]) & (st["fsm_state"] >= 2)
    assert sel.sum() > 0
    x_true = np.interp(st["t"][sel], veh["t"], veh["true_x"])
    assert np.median(np.abs(st["mocap_x"][sel] - x_true)) < 0.03
    m = flown["health"]["mocap"]
    assert m["source"] == "natnet" and m["decode_errors"] == 0 and m["latency_s"] == pytest.approx(0.01 / RATE_FACTOR,
                                                                                                    abs=2e-3)
    assert flown["emulator"]["natnet"]["frames_sent"] > 0
