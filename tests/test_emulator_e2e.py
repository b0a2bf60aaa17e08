"""End to end over loopback TCP: the ground station (LinkVehicle) and `qball emulate` fly scenario 1.

The whole 55 s mission runs 4x faster than real time (both ends take
`--rate-factor 4`: 800 Hz ticks, commands and telemetry), about 14 s of wall
time.  The station's recording is compared with an in-process simulated
flight of the same mission and seed.

What differs: over the link the vehicle gets each command one to three
control periods late (the station sends at its own rate, the emulator applies
it at its next tick, the telemetry is read at the station's next tick), and
the station's state machine reads a position that is as old, so its
transitions come a few periods later; the two clocks start apart, so sensor
noise is drawn at other instants.  A loaded machine adds stalls: a process
descheduled for a while then catches up (pacing with `loop_max_lag_s` 2 s).

The comparison is therefore made per command segment, in vehicle time: from
the moment the vehicle starts flying a new command (its own `cmd_*` in the
telemetry, `rx_cmd_*` in the recording; time `rx_t`), the position it reports
is compared with the in-process flight's from the same command change.  That
is what the link could spoil, and a stall of either process does not move it.
Tolerance: RMS < 5 cm per axis, worst < 15 cm (measured about 1 mm RMS and
at most 6 mm); the same state sequence, transitions within 0.25 s plus the
longest stall either loop saw, in flight time (measured 20-60 ms later).  The station-time comparison
(no segment alignment) is in docs/experiments/link-safety.md.

The watchdog is 40 s of flight time here (10 s of wall time at 4x) instead of
200 ms, so a loaded test machine stalling either process does not fake a link
loss; the fault tests keep the default.  Counts that depend on scheduling (how
many telemetry messages a stalled station supersedes, how many commands were in
flight when the emulator stopped) are not asserted, only what the link must
guarantee: nothing rejected, nothing torn, every telemetry message that was
sent arrives, and the flight is the in-process one.
"""
import json
import subprocess
import sys

import numpy as np
import pytest

from backend.link.compare import by_segment, transitions
from backend.link.pacing import PacedLoop
from backend.link.vehicle import LinkVehicle
from sim.mission import load_waypoint_mission
from sim.readers import read_recording
from sim.scenario import fly_mission

from conftest import link_layout_file

pytestmark = pytest.mark.e2e       # the station and `qball emulate` as separate processes

RATE_FACTOR = 4.0
SEED = 1
WAIT_S = 60.0          # emulator start-up (imports, compiled code) on a loaded machine


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("e2e")
    layout = link_layout_file(tmp / "link.yaml", watchdog_s=40.0, loop_max_lag_s=2.0)
    mission = load_waypoint_mission("scenario1")
    v = LinkVehicle("server", "tcpip://127.0.0.1:0", link=layout, waypoints=mission.waypoint_list(),
                    rate_factor=RATE_FACTOR, record_path=tmp / "station.csv")
    emu = subprocess.Popen([sys.executable, "-m", "backend.cli", "emulate", "--connect",
                            f"tcpip://127.0.0.1:{v.port}", "--layout", str(layout), "--seed", str(SEED),
                            "--rate-factor", str(RATE_FACTOR), "--record", str(tmp / "emulator.csv"),
                            "--status-every", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert v.wait_for(lambda: v.health()["rx_accepted"] > 0, WAIT_S), v.health()["last_error"]
        loop = PacedLoop(v.dt / RATE_FACTOR, v.link.timing.loop_max_lag_s)
        for k in range(int(round(mission.duration_s / v.dt))):
            loop.begin()
            v.set_input("throttle", 0.6 if k * v.dt >= mission.throttle_up_s else 0.0)
            v.tick()
            loop.end()
        health = v.health()
        health["loop_interval"] = loop.interval.summary()
    finally:
        emu.send_signal(subprocess.signal.SIGINT)
        out, err = emu.communicate(timeout=WAIT_S)
        v.wait_for(lambda: not v.health()["connected"], WAIT_S)     # the last telemetry is read
        final = v.health()
        v.close()
    emulator = json.loads(out.splitlines()[-1])
    ref = fly_mission(mission, seed=SEED).recording
    return {"health": health, "final": final, "emulator": emulator, "station": read_recording(tmp / "station.csv"),
            "vehicle": read_recording(tmp / "emulator.csv"), "ref": ref, "err": err, "rc": emu.returncode}


def test_link_was_clean(flown):
    h, e = flown["health"], flown["emulator"]
    assert flown["rc"] == 0, flown["err"]
    assert h["emulated"] is True and h["link_lost_events"] == 0 and e["link_lost_events"] == 0
    st = flown["station"]
    assert st["fsm_state"][-1] == 4 and np.all(st["land_reason"] == 0)        # it flew to the end, no failsafe
    for side in (h, e["link"]):
        assert side["rx_rejected"] == 0 and side["rx_partial_dropped"] == 0 and side["disconnects"] == 0
        assert side["tx_dropped"] == 0 and side["connects"] == 1
    # every tick is in the recording; every telemetry message sent arrived; the emulator took commands
    # only the station sent (those in flight when it shut down are lost, how many depends on scheduling)
    assert len(flown["station"]) == h["ticks"] == 11000
    assert flown["final"]["rx_accepted"] == e["link"]["tx_messages"]
    sent, got = flown["final"]["tx_messages"], e["link"]["rx_accepted"]
    assert 0 < got <= sent


def test_recording_matches_the_in_process_flight(flown):
    st, ref = flown["station"], flown["ref"]
    seg = by_segment(st, ref)
    assert seg["segments_link"] == seg["segments_ref"] == 3           # take-off, leg 1, leg 2
    for axis in ("mocap_x", "mocap_y", "mocap_z"):
        # telemetry samples compared (~10 400 after take-off on a quiet machine; a stalled station supersedes
        # some): enough for the RMS to mean something, however many were superseded
        assert seg[axis]["n"] > 100
        assert seg[axis]["rms_m"] < 0.05, (axis, seg)
        assert seg[axis]["max_m"] < 0.15, (axis, seg)
    t_link, s_link = transitions(st["t"], st["fsm_state"])
    t_ref, s_ref = transitions(ref["t"], ref["fsm_state"])
    assert s_link == s_ref == [1, 2, 3, 2, 3, 2, 3, 4]
    stall_s = max(flown["health"]["loop_interval"]["max_ms"], flown["emulator"]["tick_interval"]["max_ms"]) \
        * 1e-3 * RATE_FACTOR
    assert np.abs(np.array(t_link) - np.array(t_ref)).max() < 0.25 + stall_s
    # the emulated vehicle really went there (its own ground truth): the inverted L of scenario 1
    veh = flown["vehicle"]
    end = veh["t"] > veh["t"][-1] - 5.0
    assert np.mean(veh["true_x"][end]) == pytest.approx(-1.0, abs=0.05)
    assert np.mean(veh["true_y"][end]) == pytest.approx(-1.0, abs=0.05)
    assert np.mean(veh["true_z"][end]) == pytest.approx(0.5, abs=0.05)
