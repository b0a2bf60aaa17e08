"""`qball serve`: the ground control station on the embedded simulator (or the real Qball over QuaRC)."""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from backend.errors import UserError
from backend.commands.common import add_vehicle_options
from backend.commands.station import VEHICLE_KINDS, build_state_from_args


def register(sub) -> None:
    p = sub.add_parser("serve", help="run the ground control station (console, REST API, 3D view)",
                       description="Start the console on http://HOST:PORT/ (REST API, OpenAPI at /openapi.json, "
                                   "telemetry WebSocket at /ws/telemetry) and the viser 3D view on VISER_PORT. "
                                   "Defaults come from configs/server.yaml (127.0.0.1, 8000, 8080).")
    p.add_argument("--host", default=None, help="address to listen on (default 127.0.0.1; 0.0.0.0 for the lab network)")
    p.add_argument("--port", type=int, default=None, help="console and API port (default 8000)")
    p.add_argument("--viser-port", type=int, default=None, help="3D view port (default 8080)")
    p.add_argument("--no-view", action="store_true", help="do not start the 3D view")
    p.add_argument("--data-dir", type=Path, default=None, help="where recordings, missions and presets are kept")
    p.add_argument("--token", default=os.environ.get("QBALL_TOKEN"),
                   help="operator token (default: $QBALL_TOKEN, then configs/server.yaml, else generated and printed)")
    p.add_argument("--settings", type=Path, default=None, help="server settings YAML")
    add_vehicle_options(p)
    p.add_argument("--vehicle-file", dest="vehicle_file", type=Path, default=None, help=argparse.SUPPRESS)  # old name
    p.add_argument("--seed", type=int, default=0, help="seed of the simulator's noise")
    p.add_argument("--speed", type=float, default=1.0,
                   help="simulated seconds per wall second (training and tests; the real Qball is always 1)")
    p.add_argument("--vehicles", type=int, default=None, metavar="N",
                   help="fly N vehicles, the first N of `vehicles:` in the server settings (names, start positions, "
                        "vehicle files, links, rigid bodies): simulated, or with --vehicle-kind qball real ones, one "
                        "--link each (default: one, or as many as --link is given); the console chooses among them "
                        "and shows their separation")
    p.add_argument("--vehicle-kind", choices=VEHICLE_KINDS, default=None,
                   help="sim (default): the embedded simulator; qball: the real vehicles (or `qball emulate`) over "
                        "their links")
    p.add_argument("--link", action="append", default=None, metavar="URI",
                   help="QuaRC URI, e.g. tcpip://localhost:18005 (loopback only: `qball emulate` on this machine); "
                        "the Qball over Wi-Fi: tcpip://0.0.0.0:18005 --link-peer ITS_ADDRESS.  Once per vehicle: "
                        "the i-th --link is the i-th vehicle's (default: each vehicle's `link:` in the settings)")
    p.add_argument("--link-role", choices=["server", "client"], default=None,
                   help="server (default): listen for the vehicle (the thesis' host model); client: connect to it "
                        "(every --link)")
    p.add_argument("--link-layout", type=Path, default=None, help="link layout YAML (default configs/link/; "
                                                                  "every --link)")
    p.add_argument("--link-peer", action="append", default=None, metavar="ADDRESS",
                   help="the vehicle's address: the only client the link server accepts (needed when the link "
                        "listens beyond loopback, e.g. tcpip://0.0.0.0:18005); once per --link, or once for all")
    p.add_argument("--natnet", metavar="HOST[:PORT]", default=None,
                   help="the lab's Optitrack: Motive's NatNet command port (default port 1510), one stream for "
                        "every vehicle; the station sends each vehicle its pose up its link (--vehicle-kind qball)")
    p.add_argument("--natnet-config", type=Path, default=None,
                   help="the lab's NatNet/frame config (default configs/natnet/default.yaml)")
    p.add_argument("--natnet-body", action="append", default=None, metavar="NAME|ID",
                   help="the vehicle's rigid body in Motive, by streaming id or name, once per vehicle (default: "
                        "each vehicle's natnet_body in the settings; the first's: the config's rigid_body)")
    p.add_argument("--natnet-multicast", action="store_true", default=None,
                   help="receive frames on the multicast group (default: the config's stream.multicast)")
    p.set_defaults(func=run)


def build(args, loop_process: bool | None = False):
    """Settings, state, app (no threads started).  loop_process: the vehicle loops in a process of their own
    (backend/loopproc.py; None: as the settings' `loop_process` says, `qball serve`'s way); False: in this one."""
    from backend.app import create_app
    from backend.loopproc import remote_sessions

    state = build_state_from_args(args, loop_process, remote_sessions)
    seed_missions(state)
    return state, create_app(state)


def seed_missions(state) -> None:
    """The repository's missions (configs/missions/) are available in a new data folder."""
    from sim.config import read_yaml
    from sim.mission import MISSION_DIR
    from backend.store import MissionRejected, validate_mission

    for f in sorted(MISSION_DIR.glob("*.yaml")):
        if f.stem in state.missions.names():
            continue
        try:
            m = validate_mission(read_yaml(f), state.settings.flyable_zone, state.fsm)
        except (MissionRejected, ValueError):
            continue   # e.g. a sweep mission outside this lab's zone: not offered
        state.missions.save(m.name, m.model_dump(mode="json"))


def _check_port_free(host: str, port: int, what: str) -> None:
    """Fail now, with the port named, rather than after the loop and the 3D view have started."""
    import socket
    if port == 0:
        return
    try:
        infos = socket.getaddrinfo(host, port, socket.AF_UNSPEC, socket.SOCK_STREAM, 0, socket.AI_PASSIVE)
        with socket.socket(infos[0][0], socket.SOCK_STREAM) as sock:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind(infos[0][4])
    except OSError as e:
        raise UserError(f"{what} port {port} on {host} is not available: {e.strerror or e}") from None


def run(args) -> int:
    import uvicorn

    from backend.firstrun import Warmup, modules_to_compile

    state, app = build(args, loop_process=None)
    s = state.settings
    _check_port_free(s.host, s.port, "console")
    if not args.no_view:
        _check_port_free(s.host, s.viser_port, "3D view")
    from backend.api.diagnosis import clear_uploads
    clear_uploads(state)
    from backend import workers, deadlines
    deadlines.apply_settings(state)
    import sim as sim_package
    simulated = any(v.kind == "sim" for v in state.sessions.values())
    if simulated and sim_package.NUMBA_CACHE is not None and modules_to_compile():
        # a first run: the console answers now and says how far the compile is; Arm waits for the loop
        # (with no writable cache folder a child's compile would be lost: the loop compiles here, as before)
        print("qball serve: preparing the simulator in the background (first run: compiling the flight loop, "
              "cached after); the console answers now, Arm once it is ready", file=sys.stderr, flush=True)
        state.warmup = Warmup(state.start, lambda: all(v.running.is_set() for v in state.sessions.values())).start()
    else:
        from backend.errors import LoopUnavailable
        try:
            state.start()
        except LoopUnavailable as e:       # the loop process could not build the vehicles: a link, the Optitrack
            state.stop()
            raise UserError(str(e)) from None
    from backend.compression import Archiver
    archiver = Archiver(state.recordings_dir, state.active_recordings).start()
    if not args.no_view:
        from backend.view3d import View3D, ViewPortTaken
        try:
            state.view = View3D(state, host=s.host, port=s.viser_port)
        except ViewPortTaken as e:
            state.stop()
            raise UserError(str(e)) from None
        state.view.start()
    if state.loop_process is not None:      # once nothing above can fail (a failed start leaves priorities alone)
        state.extras["api_priority"] = deadlines.lower_process_priority(s.api_nice,
                                                                        keep=(state.loop_process.supervisor_tid,))
    workers.start()           # the workers' forkserver, from this (main) thread: it dies with the server
    if state.token_generated:
        print(f"operator token (shown once): {state.authority.token}", file=sys.stderr, flush=True)
    print(f"console: http://{s.host}:{s.port}/   3D view: "
          f"{'off' if args.no_view else f'http://{s.host}:{state.view.port}/'}   vehicle: {state.session.kind}"
          + (f" x {len(state.sessions)} ({', '.join(state.sessions)})" if len(state.sessions) > 1 else "")
          + "".join(f"   {n}: {v.vehicle.uri}" + (f" (Optitrack: NatNet {m.server[0]}:{m.server[1]}, rigid body "
                                                           f"{m.body})" if (m := v.vehicle.mocap) is not None else "")
                    for n, v in state.sessions.items() if v.kind == "qball"),
          file=sys.stderr, flush=True)
    try:
        # no lifespan events (the app has none): after its shutdown uvicorn re-raises the Ctrl-C, which would
        # otherwise interrupt the lifespan task and print its traceback
        uvicorn.run(app, host=s.host, port=s.port, log_level="warning", lifespan="off")
    finally:
        if state.warmup is not None:
            state.warmup.stop()
        archiver.stop()
        if state.view:
            state.view.stop()
        state.stop()
        from backend import workers
        workers.shutdown()
    return 0
