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


def build(args, loop_process: bool | None = False):
    """Settings, state, app (no threads started).  loop_process: the vehicle loops in a process of their own
    (backend/loopproc.py; None: as the settings' `loop_process` says, `qball serve`'s way); False: in this one."""
    from backend.app import create_app

    state = build_state_from_args(args, loop_process)
    seed_missions(state)
    return state, create_app(state)


def build_state_from_args(args, loop_process: bool | None = False):
    """The station's state as the command line asks (no threads started): the vehicles' sessions here, or (see
    `build`) stand-ins for those of the loop process, which builds its own with this same function."""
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
    if getattr(args, "natnet", None) and kind != "qball":
        raise UserError("--natnet is the lab's Optitrack for a real vehicle: use it with --vehicle-kind qball "
                        "--link ...")
    if not 0 < args.speed <= 100:
        raise UserError(f"--speed must be in (0, 100] (got {args.speed})")
    links = _listed(getattr(args, "link", None))
    n = getattr(args, "vehicles", None) or max(1, len(links))
    if not 1 <= n <= len(settings.vehicles):
        raise UserError(f"--vehicles {n}: the server settings name {len(settings.vehicles)} vehicles "
                        f"({', '.join(v.name for v in settings.vehicles)}); list more under `vehicles:` (--settings)")
    given = []
    if kind == "qball":
        settings = vehicle_links(args, settings, n)
    elif links:
        raise UserError("--link is a real vehicle's: use it with --vehicle-kind qball")
    remote = settings.loop_process if loop_process is None else loop_process
    if remote:
        given = _remote_sessions(args, settings, n, sim, gains, kind)
    elif kind == "qball":
        given = _link_sessions(args, settings, n, sim, gains)
    state = build_state(settings, sim=sim, gains=gains, sessions=given, seed=args.seed, speed=args.speed,
                        vehicles=n)
    if remote:
        host = next(iter(state.sessions.values())).host
        host.on_event = lambda text, level: state.events.add(text, None, None, level)
        state.loop_process = host
    return state


def _remote_sessions(args, settings, n: int, sim, gains, kind: str) -> list:
    """The first n vehicles as the API process sees them when their loops run in the loop process."""
    from backend.loopproc import LoopProcess, RemoteSession
    from backend.state import slot_configs

    host = LoopProcess(args)
    rec_dir = Path(settings.data_dir) / "recordings"
    out = []
    for slot in settings.vehicles[:n]:
        v_sim, v_gains = slot_configs(slot, sim, gains)
        out.append((RemoteSession(host, slot.name, v_sim, v_gains, kind, kind == "sim", rec_dir, v_sim.settings.dt_s,
                                  speed=args.speed if kind == "sim" else 1.0), v_sim))
    return out


def _listed(value) -> list:
    """A repeatable flag's values (a Namespace built in code may give one value, not a list)."""
    return [] if value is None else [value] if isinstance(value, str) else list(value)


def vehicle_links(args, settings, n: int):
    """The settings with the first n vehicles' links and rigid bodies as the command line gives them: the i-th
    --link (with --link-role, --link-layout, the i-th or the only --link-peer) replaces the i-th vehicle's
    `link:`, the i-th --natnet-body its `natnet_body`.  UserError naming the flag on a count that does not
    fit, a vehicle without a link, two vehicles on one link or one rigid body."""
    from backend.link.uri import UriError, parse_uri
    from backend.settings import ServerSettings, VehicleLink
    from sim.config import ConfigError, validate

    links, peers = _listed(getattr(args, "link", None)), _listed(getattr(args, "link_peer", None))
    bodies = [int(b) if str(b).isdigit() else b for b in _listed(getattr(args, "natnet_body", None))]
    role, layout = getattr(args, "link_role", None), getattr(args, "link_layout", None)
    if links and len(links) != n:
        raise UserError(f"--vehicles {n} with {len(links)} --link: give one --link per vehicle (the i-th is the "
                        f"i-th of `vehicles:`, {', '.join(v.name for v in settings.vehicles[:n])})")
    if len(peers) not in (0, 1, n):
        raise UserError(f"{len(peers)} --link-peer for {n} vehicles: one per --link, or one for all")
    if bodies and len(bodies) != n:
        raise UserError(f"{len(bodies)} --natnet-body for {n} vehicles: one per vehicle, in --link order")
    slots = []
    for i, slot in enumerate(settings.vehicles[:n]):
        link = slot.link
        if links:
            try:
                parse_uri(links[i], allow_port_zero=True)
            except UriError as e:
                raise UserError(f"--link {links[i]}: {e}") from None
            link = VehicleLink(uri=links[i], role=role or "server", layout=layout)
        elif link is not None and (role or layout):
            link = link.model_copy(update={k: v for k, v in (("role", role), ("layout", layout)) if v})
        if link is None:
            raise UserError(f"--vehicle-kind qball needs --link tcpip://HOST:PORT for vehicle {slot.name} (once per "
                            f"vehicle), or its `link:` under `vehicles:` in the settings")
        if peers:
            link = link.model_copy(update={"peer": peers[i] if len(peers) == n else peers[0]})
        slots.append(slot.model_copy(update={"link": link, "natnet_body": bodies[i] if bodies else slot.natnet_body}))
    try:
        return validate(ServerSettings, {**settings.model_dump(),
                                         "vehicles": [s.model_dump() for s in slots] + [
                                             s.model_dump() for s in settings.vehicles[n:]]}, "command line")
    except ConfigError as e:
        raise UserError(str(e)) from None


def _link_sessions(args, settings, n: int, sim, gains) -> list:
    """The first n vehicles' sessions over their links, each with its simulator config; one NatNet client for
    the lab (--natnet) with a feed of each vehicle's rigid body.  On an error, what was opened is closed."""
    try:
        from backend.link.vehicle import LinkVehicle  # noqa: F401
    except ImportError:
        raise UserError("the QuaRC link is not installed in this build") from None
    slots = settings.vehicles[:n]
    mocap = _natnet_client(args, slots)
    out = []
    try:
        for i, slot in enumerate(slots):
            out.append(_link_session(slot, settings, sim, gains, None if mocap is None else mocap[i],
                                     tag=n > 1))
    except BaseException:
        for session, _ in out:
            session.vehicle.close()
        if mocap:
            mocap[0].client.close()
        raise
    if mocap:
        mocap[0].client.start()
    return out


def _link_session(slot, settings, sim, gains, mocap, tag: bool):
    """One real vehicle's session: a LinkVehicle over `slot.link`, its rigid body's feed `mocap` (or None)."""
    from backend.link.vehicle import LinkVehicle
    from backend.link.uri import UriError, parse_uri
    from backend.session import VehicleSession
    from backend.state import slot_configs

    import datetime as _dt

    link = slot.link
    v_sim, v_gains = slot_configs(slot, sim, gains)
    rec_dir = Path(settings.data_dir) / "recordings"
    rec_dir.mkdir(parents=True, exist_ok=True)
    # the session records each flight as the station sees it; the link's own recording keeps both
    # directions (every telemetry and command field, link state) for the whole connection
    link_rec = rec_dir / f"{_dt.datetime.now().strftime('%Y%m%d-%H%M%S')}_{slot.name + '_' if tag else ''}link.csv"
    try:
        uri = parse_uri(link.uri, allow_port_zero=link.role == "server")
    except UriError as e:
        raise UserError(f"{slot.name}: --link {link.uri}: {e}") from None
    loopback = uri.host in ("localhost", "127.0.0.1", "::1")
    if link.role == "server" and not loopback and not link.peer:
        raise UserError(f"{slot.name}: --link {link.uri} listens beyond loopback: name the vehicle with --link-peer "
                        "ADDRESS, or the first machine to connect would be flown as the vehicle")
    try:
        vehicle = LinkVehicle(role=link.role, uri=link.uri, link=link.layout, sim=v_sim, gains=v_gains,
                              record_path=link_rec, peer=link.peer, mocap=mocap,
                              mocap_bounds=settings.view.lab_bounds_m, meta={"vehicle_name": slot.name},
                              zone=settings.flyable_zone, zone_edge_m=settings.interlocks.zone_edge_tolerance_m)
    except (ValueError, OSError) as e:
        raise UserError(f"{slot.name}: --link {link.uri}: {e}") from None
    return VehicleSession(lambda *_: vehicle, v_gains, rec_dir, dt=v_sim.settings.dt_s,
                          record_tail_s=settings.record_tail_s, kind="qball"), v_sim


def _natnet_client(args, slots) -> list | None:
    """The lab's Optitrack for --natnet HOST[:PORT] (one client, not started) as each vehicle's rigid-body feed,
    or None.  Every vehicle after the first names its rigid body (--natnet-body or natnet_body)."""
    if not getattr(args, "natnet", None):
        return None
    from backend.natnet.client import NatNetClient
    from backend.natnet.config import load_natnet_config, parse_address
    cfg = load_natnet_config(args.natnet_config)
    try:
        host, port = parse_address(args.natnet, cfg.stream.command_port, "--natnet")
    except ValueError as e:
        raise UserError(str(e)) from None
    unnamed = [s.name for s in slots[1:] if s.natnet_body is None]
    if unnamed:
        raise UserError(f"--natnet with {len(slots)} vehicles: name each vehicle's rigid body (--natnet-body, once "
                        f"per vehicle, or natnet_body under `vehicles:`); {', '.join(unnamed)} has none")
    bodies = [cfg.rigid_body if slots[0].natnet_body is None else slots[0].natnet_body] + \
        [s.natnet_body for s in slots[1:]]
    if len({str(b) for b in bodies}) < len(bodies):
        raise UserError(f"--natnet-body: the NatNet config's rigid body {cfg.rigid_body} is {slots[0].name}'s (the "
                        f"first vehicle's); give each vehicle its own")
    try:
        client = NatNetClient(host, cfg, port, bodies[0], args.natnet_multicast)
    except OSError as e:
        raise UserError(str(e)) from None
    return [client.feed(b) for b in bodies]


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
    if state.loop_process is not None:
        state.extras["api_priority"] = deadlines.lower_process_priority(s.api_nice,
                                                                        keep=(state.loop_process.supervisor_tid,))
    workers.start()           # the workers' forkserver, from this (main) thread: it dies with the server
    import sim as sim_package
    simulated = any(v.kind == "sim" for v in state.sessions.values())
    if simulated and sim_package.NUMBA_CACHE is not None and modules_to_compile():
        # a first run: the console answers now and says how far the compile is; Arm waits for the loop
        # (with no writable cache folder a child's compile would be lost: the loop compiles here, as before)
        print("qball serve: preparing the simulator in the background (first run: compiling the flight loop, "
              "cached after); the console answers now, Arm once it is ready", file=sys.stderr, flush=True)
        state.warmup = Warmup(state.start, lambda: all(v.running.is_set() for v in state.sessions.values())).start()
    else:
        from backend.loopproc import LoopUnavailable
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
