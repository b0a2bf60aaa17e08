"""`qball serve`: the ground control station on the embedded simulator (or the real Qball over QuaRC)."""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from backend.errors import UserError
from backend.commands.common import add_vehicle_options, load_sim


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
    p.add_argument("--vehicles", type=int, default=1, metavar="N",
                   help="fly N simulated vehicles (the first N of `vehicles:` in the server settings: names, "
                        "start positions, vehicle files); the console chooses among them and shows their separation")
    p.add_argument("--vehicle-kind", choices=VEHICLE_KINDS, default=None,
                   help="sim (default): the embedded simulator; qball: the real vehicle (or `qball emulate`) over "
                        "--link")
    p.add_argument("--link", default=None,
                   help="QuaRC URI, e.g. tcpip://localhost:18005 (loopback only: `qball emulate` on this machine); "
                        "the Qball over Wi-Fi: tcpip://0.0.0.0:18005 --link-peer ITS_ADDRESS")
    p.add_argument("--link-role", choices=["server", "client"], default="server",
                   help="server: listen for the vehicle (the thesis' host model); client: connect to it")
    p.add_argument("--link-layout", type=Path, default=None, help="link layout YAML (default configs/link/)")
    p.add_argument("--link-peer", default=None, metavar="ADDRESS",
                   help="the vehicle's address: the only client the link server accepts (needed when the link "
                        "listens beyond loopback, e.g. tcpip://0.0.0.0:18005)")
    p.add_argument("--natnet", metavar="HOST[:PORT]", default=None,
                   help="the lab's Optitrack: Motive's NatNet command port (default port 1510); the station sends "
                        "its pose up the link (with --vehicle-kind qball)")
    p.add_argument("--natnet-config", type=Path, default=None,
                   help="the lab's NatNet/frame config (default configs/natnet/default.yaml)")
    p.add_argument("--natnet-body", default=None, metavar="NAME|ID",
                   help="the vehicle's rigid body in Motive, by streaming id or name (default: the config's)")
    p.add_argument("--natnet-multicast", action="store_true", default=None,
                   help="receive frames on the multicast group (default: the config's stream.multicast)")
    p.set_defaults(func=run)


VEHICLE_KINDS = ("sim", "qball")


def vehicle_kind(args) -> str:
    """What the station flies: `--vehicle-kind`; `--vehicle sim|qball` (its meaning before `--vehicle` named a
    vehicle file, as in `qball sim`) still works, with a deprecation message."""
    kind = getattr(args, "vehicle_kind", None)
    old = getattr(args, "vehicle_file", None)
    if old is not None and str(old) in VEHICLE_KINDS and not Path(old).is_file():
        print(f"qball serve: --vehicle {old} is deprecated: say --vehicle-kind {old} (--vehicle names a vehicle "
              f"file, as in qball sim)", file=sys.stderr)
        if kind is not None and kind != str(old):
            raise UserError(f"--vehicle {old} and --vehicle-kind {kind} disagree")
        kind, args.vehicle_file = str(old), None
    legacy = getattr(args, "vehicle", None)          # a Namespace built by code written before --vehicle-kind
    if kind is None and legacy in VEHICLE_KINDS:
        kind = legacy
    args.vehicle_kind = kind or "sim"
    return args.vehicle_kind


def build(args):
    """Settings, state, app (no threads started)."""
    from backend.app import create_app
    from backend.settings import load_settings
    from backend.state import build_state
    from sim.config import validate
    from backend.settings import ServerSettings

    settings = load_settings(args.settings)
    over = {k: v for k, v in (("host", args.host), ("port", args.port), ("viser_port", args.viser_port),
                              ("data_dir", args.data_dir), ("operator_token", args.token)) if v is not None}
    if over:
        settings = validate(ServerSettings, {**settings.model_dump(), **over}, "command line")
    kind = vehicle_kind(args)
    sim, gains = load_sim(args)
    session = None
    if getattr(args, "natnet", None) and kind != "qball":
        raise UserError("--natnet is the lab's Optitrack for a real vehicle: use it with --vehicle-kind qball "
                        "--link ...")
    if kind == "qball":
        if not args.link:
            raise UserError("--vehicle-kind qball needs --link tcpip://HOST:PORT")
        session = _link_session(args, settings, sim, gains)
    if not 0 < args.speed <= 100:
        raise UserError(f"--speed must be in (0, 100] (got {args.speed})")
    n = getattr(args, "vehicles", 1)
    if not 1 <= n <= len(settings.vehicles):
        raise UserError(f"--vehicles {n}: the server settings name {len(settings.vehicles)} vehicles "
                        f"({', '.join(v.name for v in settings.vehicles)}); list more under `vehicles:` (--settings)")
    if session is not None and n > 1:
        raise UserError("--vehicles N flies simulated vehicles; with --vehicle-kind qball the station flies one link")
    state = build_state(settings, sim=sim, gains=gains, session=session, seed=args.seed, speed=args.speed,
                        vehicles=n)
    seed_missions(state)
    return state, create_app(state)


def _link_session(args, settings, sim, gains):
    try:
        from backend.link.vehicle import LinkVehicle
    except ImportError:
        raise UserError("the QuaRC link is not installed in this build") from None
    from backend.session import VehicleSession

    import datetime as _dt

    rec_dir = Path(settings.data_dir) / "recordings"
    rec_dir.mkdir(parents=True, exist_ok=True)
    # the session records each flight as the station sees it; the link's own recording keeps both
    # directions (every telemetry and command field, link state) for the whole connection
    link_rec = rec_dir / f"{_dt.datetime.now().strftime('%Y%m%d-%H%M%S')}_link.csv"
    from backend.link.uri import UriError, parse_uri
    try:
        uri = parse_uri(args.link, allow_port_zero=args.link_role == "server")
    except UriError as e:
        raise UserError(f"--link: {e}") from None
    loopback = uri.host in ("localhost", "127.0.0.1", "::1")
    if args.link_role == "server" and not loopback and not getattr(args, "link_peer", None):
        raise UserError(f"--link {args.link} listens beyond loopback: name the vehicle with --link-peer ADDRESS, "
                        "or the first machine to connect would be flown as the vehicle")
    mocap = _natnet_client(args)
    try:
        vehicle = LinkVehicle(role=args.link_role, uri=args.link, link=args.link_layout, sim=sim, gains=gains,
                              record_path=link_rec, peer=getattr(args, "link_peer", None), mocap=mocap,
                              mocap_bounds=settings.view.lab_bounds_m)
    except (ValueError, OSError) as e:
        if mocap is not None:
            mocap.close()
        raise UserError(f"--link {args.link}: {e}") from None
    if mocap is not None:
        mocap.start()
    return VehicleSession(lambda *_: vehicle, gains, rec_dir,
                          dt=sim.settings.dt_s, record_tail_s=settings.record_tail_s, kind="qball")


def _natnet_client(args):
    """The station's Optitrack for --natnet HOST[:PORT] (not started), or None."""
    if not getattr(args, "natnet", None):
        return None
    from backend.natnet.client import NatNetClient
    from backend.natnet.config import load_natnet_config, parse_address
    cfg = load_natnet_config(args.natnet_config)
    try:
        host, port = parse_address(args.natnet, cfg.stream.command_port, "--natnet")
    except ValueError as e:
        raise UserError(str(e)) from None
    body = args.natnet_body
    if body is not None and body.isdigit():
        body = int(body)
    try:
        return NatNetClient(host, cfg, port, body, args.natnet_multicast)
    except OSError as e:
        raise UserError(str(e)) from None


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

    state, app = build(args)
    s = state.settings
    _check_port_free(s.host, s.port, "console")
    if not args.no_view:
        _check_port_free(s.host, s.viser_port, "3D view")
    from backend.api.diagnosis import clear_uploads
    clear_uploads(state)
    from backend import workers, deadlines
    deadlines.apply_settings(state)
    workers.start()           # the workers' forkserver, from this (main) thread: it dies with the server
    import sim as sim_package
    if state.session.kind == "sim" and sim_package.NUMBA_CACHE is not None and modules_to_compile():
        # a first run: the console answers now and says how far the compile is; Arm waits for the loop
        # (with no writable cache folder a child's compile would be lost: the loop compiles here, as before)
        print("qball serve: preparing the simulator in the background (first run: compiling the flight loop, "
              "cached after); the console answers now, Arm once it is ready", file=sys.stderr, flush=True)
        state.warmup = Warmup(state.start, lambda: all(v.running.is_set() for v in state.sessions.values())).start()
    else:
        state.start()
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
    if state.token_generated:
        print(f"operator token (shown once): {state.authority.token}", file=sys.stderr, flush=True)
    print(f"console: http://{s.host}:{s.port}/   3D view: "
          f"{'off' if args.no_view else f'http://{s.host}:{state.view.port}/'}   vehicle: {state.session.kind}"
          + (f" x {len(state.sessions)} ({', '.join(state.sessions)})" if len(state.sessions) > 1 else "")
          + (f"   Optitrack: NatNet {mocap.server[0]}:{mocap.server[1]}, rigid body {mocap.body}"
             if (mocap := state.session.vehicle.mocap) is not None else ""),
          file=sys.stderr, flush=True)
    try:
        uvicorn.run(app, host=s.host, port=s.port, log_level="warning")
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
