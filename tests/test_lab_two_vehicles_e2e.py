"""Two real vehicles in one station: `qball serve --vehicle-kind qball --link A --link B --natnet ... --natnet-body 1
--natnet-body Qball2` (parsed by the real command line, built as the command builds it) against two `qball emulate`
processes, each on its own link port; the first plays the lab's Motive (`--natnet-out`, rigid body 1), the second
joins that one stream with its own rigid body (`--natnet-join`, id 2, Qball2), so the station reads both vehicles
from one NatNet client, as a lab reads one Motive.

The flight, in real time (the link has no faster mode: each emulator's onboard clock is the wall's):
1. the thesis' exchange (configs/missions/idvd_exchange.yaml, its plans unchanged; the hover at the starts shortened
   from 20 s to 3 s so the test stays under two minutes), armed on both; each vehicle flies its plan over its own
   link on the pose the station measured for its own rigid body; the station lands both at the goals;
2. a forced too-close case: qb1 hovers at its goal and qb2 is sent to 0.45 m of it, inside the two cages
   (0.6 m): the station's separation reports it as the console alarms it (cages touch), as for simulated vehicles;
3. Land all (a land request per vehicle, as the console's button sends): both vehicles land over their links,
   the onboard flag_land set and the motors stopped.

The watchdog is raised to 5 s and the station's motion-capture timeout to 1.5 s (0.5 s in the lab) so a loaded
two-core machine (three processes, five loops) does not fake a loss; the vehicles keep their own 0.5 s.
"""
import json
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from backend.cli import build_parser
from backend.commands.serve import build
from sim.config import CONFIG_DIR, read_yaml
from sim.guidance import waypoints as W
from sim.mission import MISSION_DIR
from sim.readers import read_recording

from conftest import link_layout_file
from server_fixtures import TOKEN, auth, client_for, wait_for

pytestmark = [pytest.mark.e2e, pytest.mark.slow]
WAIT_S = 120.0
# where the emulated vehicles stand: at the exchange's starts (qball_a's (-1.5, 0.6), qball_b's (1.5, -0.6)); qb1 on
# the flyable zone's edge (x -1.5), where the station's take-off set-point (the measured position, with the
# Optitrack's noise) is outside half the time: the station sends it on the edge (interlocks.zone_edge_tolerance_m),
# which the onboard geofence takes (before that, 2 runs of 7 stayed on the ground in take_off)
STARTS = {"qb1": (-1.5, 0.6), "qb2": (1.5, -0.6)}
CLOSE_M = 0.45                                             # the forced case: qb2 this far from qb1
HEIGHT_M = 0.7


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _settings_file(tmp):
    d = read_yaml(CONFIG_DIR / "server.yaml")
    d.update(data_dir=str(tmp / "data"), operator_token=TOKEN,
             vehicles=[{"name": n, "start_position_m": [x, y, 0.0]} for n, (x, y) in STARTS.items()])
    f = tmp / "server.yaml"
    f.write_text(yaml.safe_dump(d))
    return f


def _waypoint_mission(name, x, y):
    return {"name": name, "kind": "waypoints", "duration_s": 120.0, "throttle_up_s": 1.0, "land_at_end": False,
            "waypoints": [{"x_m": x, "y_m": y, "height_m": HEIGHT_M, "wait_s": 0.0}]}


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lab2")
    layout = link_layout_file(tmp / "link.yaml", watchdog_s=5.0, loop_max_lag_s=2.0)
    settings = _settings_file(tmp)
    ports = {n: free_port() for n in STARTS}
    natnet = free_port(socket.SOCK_DGRAM)
    argv = ["serve", "--settings", str(settings), "--vehicle-kind", "qball", "--no-view",
            "--link", f"tcpip://127.0.0.1:{ports['qb1']}", "--link", f"tcpip://127.0.0.1:{ports['qb2']}",
            "--link-layout", str(layout), "--natnet", f"127.0.0.1:{natnet}",
            "--natnet-body", "1", "--natnet-body", "Qball2"]
    mp = pytest.MonkeyPatch()
    load = W.load_fsm_config
    mp.setattr(W, "load_fsm_config", lambda *a, **k: load(*a, **k).model_copy(update={"mocap_timeout_s": 1.5}))
    state, app = build(build_parser().parse_args(argv))
    for s in state.sessions.values():          # the loops real-time where permitted, as `qball serve` runs them
        s.realtime_priority = state.settings.loop_realtime_priority
    state.start()
    emus = {}
    for i, (name, (x, y)) in enumerate(STARTS.items()):
        natnet_arg = (["--natnet-out", f"127.0.0.1:{natnet}", "--natnet-body-id", "1"] if i == 0 else
                      ["--natnet-join", f"127.0.0.1:{natnet}", "--natnet-body-id", "2"])
        emus[name] = subprocess.Popen(
            [sys.executable, "-m", "backend.cli", "emulate", "--connect", f"tcpip://127.0.0.1:{ports[name]}",
             "--layout", str(layout), "--settings", str(settings), "--seed", str(i + 1), "--start", str(x), str(y),
             "0", "--record", str(tmp / f"emulator_{name}.csv"), "--status-every", "0", *natnet_arg],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out = {"tmp": tmp, "state": state}
    failed = None
    try:
        with client_for(state) as c:
            out.update(_fly(c, state))
    except AssertionError as e:
        failed = e
    finally:
        for p in emus.values():
            p.send_signal(subprocess.signal.SIGINT)
        out["emulators"] = {}
        for n, p in emus.items():
            o, e = p.communicate(timeout=60)
            out["emulators"][n] = json.loads(o.splitlines()[-1]) if o.strip() else {"stderr": e}
            out["emulators"][n]["stderr"] = e[-2000:]
        state.stop()
        for s in state.sessions.values():
            s.vehicle.close()
        mp.undo()
    if failed is not None:
        emu = {n: {k: v.get(k) for k in ("state", "commands_outside_zone", "link_lost_events", "stderr")}
               for n, v in out["emulators"].items()}
        raise AssertionError(f"{failed}; emulators: {emu}") from None
    out["vehicle"] = {n: read_recording(tmp / f"emulator_{n}.csv") for n in STARTS}
    out["station"] = {n: read_recording(tmp / "data" / "recordings" / r) for n, r in out["recordings"].items()}
    return out


def _tel(c, name):
    return c.get("/api/status", params={"vehicle": name}).json()["telemetry"] or {}


def _until(c, pred, what, timeout=WAIT_S):
    try:
        return wait_for(pred, timeout=timeout, period=0.05)
    except AssertionError:
        keep = ("fsm_state_name", "land_reason_name", "sonar", "mocap_x", "mocap_y", "flag_mocap_lost")
        seen = {n: {k: _tel(c, n).get(k) for k in keep} for n in STARTS}
        raise AssertionError(f"{what} not reached: {seen}") from None


def _fly(c, state) -> dict:
    names = list(STARTS)
    _until(c, lambda: all((t := _tel(c, n).get("link", {})).get("connected") and t["mocap"]["trusted"]
                          for n in names), "both links up, both rigid bodies trusted")
    health = {n: _tel(c, n)["link"]["mocap"] for n in names}
    h = auth(c.post("/api/control/acquire", json={"operator": "lab"}, headers=auth()).json()["lease"])

    # 1. the exchange
    ex = read_yaml(MISSION_DIR / "idvd_exchange.yaml")
    ex.update(name="exchange_lab", hover_before_s=3.0)
    assert c.post("/api/missions", json=ex, headers=auth()).status_code in (200, 201)
    r = c.post("/api/vehicle/arm", json={"mission": "exchange_lab"}, headers=h)
    assert r.status_code == 200, r.text
    assert {n: v["plan"] for n, v in r.json()["vehicles"].items()} == {"qb1": "qball_a", "qb2": "qball_b"}
    feeders = {n: s.feeder for n, s in state.sessions.items()}
    recordings = {n: v["recording"] for n, v in r.json()["vehicles"].items()}
    for n in names:
        assert c.post("/api/vehicle/takeoff", params={"vehicle": n}, headers=h).status_code == 200
    _until(c, lambda: all(f.t_start is not None for f in feeders.values()), "the plans started together")
    duration = float(feeders["qb1"].plan.reference.t[-1])
    _until(c, lambda: all(_tel(c, n).get("fsm_state") == W.ST_LANDED for n in names), "both landed at their goals",
           timeout=duration + WAIT_S)
    exchange_sep = c.get("/api/fleet").json()["separation"][0]

    # 2. too close: qb1 hovers where it is, qb2 comes to CLOSE_M of it
    x1, y1 = _tel(c, "qb1")["mocap_x"], _tel(c, "qb1")["mocap_y"]
    for name, (x, y) in (("hold_a", (x1, y1)), ("close_b", (x1, y1 + CLOSE_M))):
        assert c.post("/api/missions", json=_waypoint_mission(name, x, y), headers=auth()).status_code in (200, 201)
    for n, m in (("qb1", "hold_a"), ("qb2", "close_b")):
        r = c.post("/api/vehicle/arm", params={"vehicle": n}, json={"mission": m}, headers=h)
        assert r.status_code == 200, r.text
        recordings[f"{n}_close"] = r.json()["recording"]
        assert c.post("/api/vehicle/takeoff", params={"vehicle": n}, headers=h).status_code == 200
    contact = c.get("/api/fleet").json()["separation"][0]["contact_m"]

    def too_close():
        f = c.get("/api/fleet").json()
        hovering = all(v["state"] in ("hover_at_waypoint", "continuous_hover") for v in f["vehicles"])
        return hovering and f["separation"][0]["now_m"] < contact and f
    fleet_close = _until(c, too_close, "both hovering closer than their cages")

    # 3. Land all
    t0 = time.monotonic()
    for n in names:
        assert c.post("/api/vehicle/land", params={"vehicle": n}, headers=h).status_code == 200
    _until(c, lambda: all(_tel(c, n).get("fsm_state") == W.ST_LANDED for n in names), "Land all landed both")
    land_all_s = time.monotonic() - t0
    return {"health": health, "feeders": feeders, "duration": duration, "recordings": recordings,
            "exchange_separation": exchange_sep, "fleet_close": fleet_close, "land_all_s": land_all_s,
            "links": {n: _tel(c, n)["link"] for n in names}}


def _land_s(veh) -> float:
    """Onboard, from Land all's land command to landed (the last flight), s."""
    restart = np.flatnonzero(np.diff(veh["t"]) < 0)
    first = restart[-1] + 1 if restart.size else 0
    got = np.flatnonzero(veh["rx_land"][first:] > 0.5) + first
    done = np.flatnonzero(veh["fsm_state"][got[0]:] == W.ST_LANDED) + got[0]
    return float(veh["t"][done[0]] - veh["t"][got[0]])


def _figures(flown) -> dict:
    """Max tracking error of each plan (the station's Optitrack from the reference it sent), the least
    separation of the exchange (aligned on plan time), Land all's time."""
    err, tracks = {}, {}
    for n in STARTS:
        rec = flown["station"][n]
        follow = (rec["guidance"] == 1) & (rec["fsm_state"] <= 4) & np.isfinite(rec["mocap_x"])
        p = np.column_stack([rec[f"mocap_{k}"] for k in "xyz"])[follow]
        ref = np.column_stack([rec[f"cmd_{k}"] for k in "xyz"])[follow]
        err[n] = float(np.linalg.norm(p - ref, axis=1).max())
        tracks[n] = (rec["t"][follow] - flown["feeders"][n].t_start, p)
    t = np.arange(0.0, flown["duration"], 0.05)
    a, b = (np.column_stack([np.interp(t, tracks[n][0], tracks[n][1][:, k]) for k in range(3)]) for n in STARTS)
    return {"max_tracking_error_m": err, "min_separation_m": float(np.linalg.norm(a - b, axis=1).min()),
            "station_min_separation_m": flown["exchange_separation"]["min_m"],
            "too_close_separation_m": flown["fleet_close"]["separation"][0]["now_m"],
            "land_all_to_both_landed_s": flown["land_all_s"],
            "onboard_land_s": {n: _land_s(flown["vehicle"][n]) for n in STARTS}}


def test_each_vehicle_reads_its_own_rigid_body_from_one_stream(flown):
    h = flown["health"]
    assert (h["qb1"]["rigid_body_id"], h["qb2"]["rigid_body_id"]) == (1, 2)      # Qball2 resolved by name
    assert h["qb1"]["server"] == h["qb2"]["server"] and h["qb1"]["bodies_read"] == 2
    assert all(m["source"] == "natnet" and m["decode_errors"] == 0 for m in h.values())
    clients = {id(s.vehicle.mocap.client) for s in flown["state"].sessions.values()}
    assert len(clients) == 1                                                     # one client for the lab
    # each link its own port, no loss, recordings named after their vehicle
    assert flown["links"]["qb1"]["port"] != flown["links"]["qb2"]["port"]
    assert all(lk["link_lost_events"] == 0 for lk in flown["links"].values())
    for n, rec in flown["recordings"].items():
        assert f"_{n.split('_')[0]}" in rec
    natnet = flown["emulators"]["qb1"]["natnet"]
    assert natnet["rigid_bodies"] == {"1": "Qball", "2": "Qball2"}          # the stream's model list (JSON keys)
    assert natnet["frames_passed"] > 0 and natnet["join_refused"] == 0


def test_the_exchange_flies_over_two_links_apart(flown):
    fig = _figures(flown)
    print(json.dumps(fig))
    goals = {"qb1": (1.5, -0.6), "qb2": (-1.5, 0.6)}
    for n, (gx, gy) in goals.items():
        veh = flown["vehicle"][n]
        # the vehicle flew on the pose the station sent it (its own body's), and ended at its goal
        on = (veh["fsm_state"] >= 1) & np.isfinite(veh["mocap_x"])
        assert np.array_equal(veh["mocap_x"][on], veh["rx_mocap_x"][on])
        st = flown["station"][n]
        assert st.meta["vehicle_name"] == n
        landed = st["fsm_state"] == W.ST_LANDED
        why = {W.LAND_REASONS[int(k)] for k in np.unique(st["land_reason"])} - {""}
        assert np.hypot(st["mocap_x"][landed][-1] - gx, st["mocap_y"][landed][-1] - gy) < 0.15, \
            f"{n} landed away from its goal; land reasons {sorted(why)}"      # mission_end when all is well
    assert max(fig["max_tracking_error_m"].values()) < 0.2, fig
    assert fig["min_separation_m"] > 0.6, fig                       # never closer than the two cages
    assert fig["station_min_separation_m"] > 0.6, fig


def test_too_close_is_reported_and_land_all_lands_both_over_their_links(flown):
    sep = flown["fleet_close"]["separation"][0]
    assert sep["now_m"] < sep["contact_m"] == pytest.approx(0.6)
    assert sep["now_m"] == pytest.approx(CLOSE_M, abs=0.1)
    for n in STARTS:
        veh = flown["vehicle"][n]
        restart = np.flatnonzero(np.diff(veh["t"]) < 0)             # its clock restarts with each flight
        first = restart[-1] + 1 if restart.size else 0
        got = np.flatnonzero(veh["rx_land"][first:] > 0.5) + first     # the last flight's: Land all
        assert got.size, f"{n}: Land all's land command did not arrive"
        assert veh["fsm_state"][got[0] - 1] == W.ST_CONT_HOVER          # it was hovering when told to land
        assert veh["flag_land"][got[0]:].min() == 1.0                   # onboard: landing from then on
        pwm = np.column_stack([veh[f"pwm{k}"] for k in range(1, 5)])
        # motors stopped: no thrust commanded, every ESC at the pulse it had standing before the first flight
        assert veh["u_th"][-1] == 0.0 and np.all(pwm[-1] == pwm[0]), f"{n}: motors still running at the end"
        assert veh["fsm_state"][-1] == W.ST_LANDED and veh["true_z"][-1] < 0.05
