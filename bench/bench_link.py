"""Link soak and end-to-end comparison: the ground station and `qball emulate` over loopback TCP.

    python bench/bench_link.py [--minutes 10] [--rate-factor 1] [--seed 0] [--out DIR] [--watchdog S]
    python bench/bench_link.py --compare [--rate-factor 4] [--seed 1] [--out DIR]

Soak (default): a bounded flight of `--minutes` of flight time at 200 Hz (real
time unless --rate-factor): the station (`LinkVehicle`, stream server on a
free loopback port) runs scenario 1's waypoints over and over, the emulator
(a subprocess, stream client) flies them.  Prints one JSON object: messages
sent, received, rejected, dropped in both directions, link losses, and the
loop timing of both ends (tick work and tick-to-tick interval: mean, p99,
worst; skipped periods).

--compare: scenario 1 once, end to end, compared with an in-process flight of
the same mission and seed (`backend.link.compare`: per command segment on the
vehicle's clock, and sample by sample on the station's clock), plus the
command + telemetry round trip measured from the state machine's transitions.

--watchdog S and --max-lag S override the link config's `timing.watchdog_s` and
`timing.loop_max_lag_s` (both ends): on a loaded shared machine, process stalls
longer than the 200 ms default land the vehicle, which ends the soak's flying.

Timings are wall clock on a shared machine: nothing here is asserted, and the
test suite never runs it.
"""
from __future__ import annotations

import argparse
import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from backend.link.compare import by_segment, by_station_time  # noqa: E402
from backend.link.layout import load_link_config  # noqa: E402
from backend.link.pacing import PacedLoop  # noqa: E402
from backend.link.vehicle import LinkVehicle  # noqa: E402
from sim.mission import load_waypoint_mission  # noqa: E402
from sim.readers import read_recording  # noqa: E402

START_WAIT_S = 60.0   # emulator start-up (imports, compiled code)
STOP_WAIT_S = 30.0


def link_config(args, out: Path) -> Path | None:
    """The link config both ends use: --layout, with --watchdog / --max-lag applied (written to out)."""
    if args.watchdog is None and args.max_lag is None:
        return args.layout
    d = load_link_config(args.layout).model_dump()
    if args.watchdog is not None:
        d["timing"]["watchdog_s"] = args.watchdog
    if args.max_lag is not None:
        d["timing"]["loop_max_lag_s"] = args.max_lag
    path = out / "link.yaml"
    path.write_text(yaml.safe_dump(d))
    return path


def fly(args, waypoints, duration_s: float, throttle_up_s: float, out: Path) -> dict:
    layout = link_config(args, out)
    link = load_link_config(layout)
    v = LinkVehicle("server", "tcpip://127.0.0.1:0", link=link, waypoints=waypoints, rate_factor=args.rate_factor,
                    record_path=out / "station.csv", meta={"bench": "bench_link"})
    cmd = [sys.executable, "-m", "backend.cli", "emulate", "--connect", f"tcpip://127.0.0.1:{v.port}",
           "--seed", str(args.seed), "--rate-factor", str(args.rate_factor), "--record", str(out / "emulator.csv"),
           "--status-every", "0"] + (["--layout", str(layout)] if layout else [])
    emu = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        if not v.wait_for(lambda: v.health()["rx_accepted"] > 0, START_WAIT_S):
            raise SystemExit(f"emulator did not connect: {v.health()['last_error']}")
        loop = PacedLoop(v.dt / args.rate_factor, link.timing.loop_max_lag_s)
        n = int(round(duration_s / v.dt))
        wall0 = time.perf_counter()
        last_report = wall0
        for k in range(n):
            loop.begin()
            v.set_input("throttle", 0.6 if k * v.dt >= throttle_up_s else 0.0)
            v.tick()
            loop.end()
            if time.perf_counter() - last_report > 60.0:
                last_report = time.perf_counter()
                print(f"  {k * v.dt:7.1f} / {duration_s:.0f} s flown, state {v.state}", file=sys.stderr, flush=True)
        wall = time.perf_counter() - wall0
    finally:
        emu.send_signal(signal.SIGINT)
        out_text, err = emu.communicate(timeout=STOP_WAIT_S)
        # let the station read the last telemetry in flight, then count
        v.wait_for(lambda: not v.health()["connected"], STOP_WAIT_S)
        station = v.health()
        v.close()
    if emu.returncode != 0:
        raise SystemExit(f"emulator failed ({emu.returncode}): {err[-2000:]}")
    e = json.loads(out_text.splitlines()[-1])
    el = e["link"]
    station.pop("events", None)
    return {
        "flight_s": duration_s, "wall_s": wall, "rate_factor": args.rate_factor, "seed": args.seed,
        "watchdog_s": link.timing.watchdog_s, "loop_max_lag_s": link.timing.loop_max_lag_s,
        "telemetry": {"sent": el["tx_messages"], "received": station["rx_messages"],
                      "accepted": station["rx_accepted"], "rejected": station["rx_rejected"],
                      "dropped_sender": el["tx_dropped"], "partial_dropped": station["rx_partial_dropped"],
                      "lost_in_transit": el["tx_messages"] - station["rx_messages"],
                      "superseded_before_a_tick": station["rx_superseded"]},
        "commands": {"sent": station["tx_messages"], "received": el["rx_messages"], "accepted": el["rx_accepted"],
                     "rejected": el["rx_rejected"], "dropped_sender": station["tx_dropped"],
                     "in_flight_at_shutdown": station["tx_messages"] - el["rx_messages"]},
        "link_lost_events": {"station": station["link_lost_events"], "emulator": e["link_lost_events"]},
        "disconnects": {"station": station["disconnects"] - 1, "emulator": el["disconnects"]},  # minus the final stop
        "layout_mismatches": station["layout_mismatches"] + el["layout_mismatches"],
        "station_loop": {"tick_work": loop.work.summary(), "tick_interval": loop.interval.summary(),
                         "skipped_periods": loop.skipped_periods},
        "emulator_loop": {"tick_work": e["tick_work"], "tick_interval": e["tick_interval"],
                          "skipped_periods": e["skipped_periods"]},
        "final_state": {"station": station["state"], "emulator": e["state"]},
        "first_landing_s": first_landing(out / "station.csv"),
        "recordings": [str(out / "station.csv"), str(out / "emulator.csv")],
    }


def first_landing(path: Path) -> dict | None:
    """When and why the station's state machine first went to Landing (None: it never did)."""
    rec = read_recording(path)
    i = np.flatnonzero(rec["fsm_state"] == 5)
    if not i.size:
        return None
    from sim.guidance.waypoints import LAND_REASONS
    return {"t_s": float(rec["t"][i[0]]), "reason": LAND_REASONS[int(rec["land_reason"][i[0]])]}


def round_trip_s(station, vehicle) -> float:
    """Command + telemetry latency (flight time) from the station's state transitions.

    The emulator records when it received each new station state (its clock);
    the station records the vehicle clock of the newest telemetry at each of its
    ticks.  (seen - sent) = offset + command latency; rx_t - t = offset -
    telemetry latency; the difference is the round trip, including tick
    quantisation on both ends.
    """
    st_t, st_s = station["t"], station["fsm_state"]
    sent = st_t[np.flatnonzero(np.diff(st_s) != 0) + 1]
    known = np.isfinite(vehicle["rx_fsm_state"])        # before the first command it is blank
    vt, rs = vehicle["t"][known], vehicle["rx_fsm_state"][known]
    seen = vt[np.flatnonzero(np.diff(rs) != 0) + 1]
    if len(seen) != len(sent):
        return math.nan
    offset_minus_tel = float(np.nanmedian(station["rx_t"] - station["t"]))
    return float(np.median(seen - sent) - offset_minus_tel)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="soak: minutes of flight (default 10)")
    ap.add_argument("--rate-factor", type=float, default=1.0, help="both ends k x real time (default 1)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--layout", type=Path, default=None, help="link config (default configs/link/default.yaml)")
    ap.add_argument("--watchdog", type=float, default=None, help="override timing.watchdog_s (s of flight time)")
    ap.add_argument("--max-lag", type=float, default=None, help="override timing.loop_max_lag_s (s)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/qball_link_bench"))
    ap.add_argument("--compare", action="store_true", help="scenario 1 end to end vs in-process, instead of the soak")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    mission = load_waypoint_mission("scenario1")
    if args.compare:
        from sim.scenario import fly_mission
        res = fly(args, mission.waypoint_list(), mission.duration_s, mission.throttle_up_s, args.out)
        station, vehicle = read_recording(args.out / "station.csv"), read_recording(args.out / "emulator.csv")
        ref = fly_mission(mission, seed=args.seed).recording
        res["by_segment"] = by_segment(station, ref)
        res["by_station_time"] = by_station_time(station, ref)
        res["round_trip_s"] = round_trip_s(station, vehicle)
    else:
        duration = args.minutes * 60.0
        cycle = mission.waypoint_list()
        reps = max(1, math.ceil(duration / sum(w.wait_s + 5.0 for w in cycle)))
        res = fly(args, cycle * reps, duration, mission.throttle_up_s, args.out)
    print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
