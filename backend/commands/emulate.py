"""`qball emulate --connect URI | --listen URI`: a stand-in Qball-X4 on the QuaRC stream.

The simulator with the vehicle's onboard software (backend/emulator), speaking
the link layouts of `--layout` (default configs/link/default.yaml) in either
role, at 200 Hz real time (x `--rate-factor`).  Prints one JSON line when it
is up (`{"event": "started", ..., "port": N}`: the bound port when listening on
port 0) and one when it stops (`{"event": "stopped", ...}` with its counters and
loop timing).  Ctrl-C (or SIGTERM) stops it cleanly.
"""
from __future__ import annotations

import json
import signal
import sys
import threading
from pathlib import Path

from backend.errors import UserError
from backend.commands.common import add_vehicle_options, add_zone_option, load_sim


def register(sub) -> None:
    p = sub.add_parser("emulate", help="run an emulated Qball-X4 on the QuaRC TCP stream",
                       description="A stand-in Qball process: the simulator plus the onboard flight software, "
                                   "speaking the link layouts, connecting to or listening for the ground station.")
    role = p.add_mutually_exclusive_group(required=True)
    role.add_argument("--connect", metavar="URI", help="connect to the station's stream server, "
                                                       "e.g. tcpip://localhost:18005 (the thesis' setup)")
    role.add_argument("--listen", metavar="URI", help="listen for the station, e.g. tcpip://0.0.0.0:18005 "
                                                      "(port 0: any free port, printed at start)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random generator (default 0)")
    add_vehicle_options(p)
    add_zone_option(p)
    p.add_argument("--layout", type=Path, default=None, help="link config YAML (default configs/link/default.yaml)")
    p.add_argument("--byte-order", choices=["little", "big"], default=None, help="override the layout's byte order")
    p.add_argument("--rate-factor", type=float, default=1.0, help="run k times faster than real time (default 1)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many simulated seconds")
    p.add_argument("--record", type=Path, default=None, help="write the emulator's own recording (with true_ columns)")
    p.add_argument("--start", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "Z"),
                   help="start position in W, m")
    p.add_argument("--status-every", type=float, default=5.0, help="seconds between status lines on stderr (0: none)")
    p.add_argument("--natnet-out", metavar="HOST:PORT", default=None,
                   help="play the lab's Optitrack: serve the vehicle's pose as NatNet frames (Motive's command port "
                        "on HOST:PORT, 0: any free port); the vehicle then flies on the pose the station sends back")
    p.add_argument("--natnet-join", metavar="HOST:PORT", default=None,
                   help="another vehicle in the same lab: stream this vehicle's rigid body through the Optitrack "
                        "of the emulator that serves --natnet-out on HOST:PORT (this machine), as one Motive "
                        "streams every body of the lab")
    p.add_argument("--natnet-body-id", type=int, default=None, metavar="ID",
                   help="this vehicle's rigid-body streaming id (default: the config's emulator.rigid_body_id)")
    p.add_argument("--natnet-body-name", default=None, metavar="NAME",
                   help="its name in the model list (default: the config's, with the id when not the config's)")
    p.add_argument("--natnet-config", type=Path, default=None,
                   help="the lab's NatNet/frame config (default configs/natnet/default.yaml)")
    p.add_argument("--natnet-multicast", action="store_true", default=None,
                   help="also send frames to the config's multicast group (default: the config's stream.multicast)")
    p.set_defaults(func=run)


def run(args) -> int:
    from backend.emulator.runner import Emulator
    from backend.link.layout import load_link_config
    from backend.link.stream import LinkError
    from backend.link.uri import UriError, parse_uri

    if not args.rate_factor > 0:
        raise UserError(f"--rate-factor must be > 0 (got {args.rate_factor})")
    if args.duration is not None and not args.duration > 0:
        raise UserError(f"--duration must be > 0 (got {args.duration})")
    role, uri = ("client", args.connect) if args.connect else ("server", args.listen)
    try:
        parse_uri(uri, allow_port_zero=role == "server")
    except UriError as e:
        raise UserError(f"--{'connect' if args.connect else 'listen'}: {e}") from None
    link = load_link_config(args.layout)
    if args.byte_order:
        link = link.with_byte_order(args.byte_order)
    sim, gains = load_sim(args)
    from backend.settings import load_settings
    zone = load_settings(args.settings).flyable_zone
    x, y, _ = args.start
    if not (zone.x_m[0] <= x <= zone.x_m[1] and zone.y_m[0] <= y <= zone.y_m[1]):
        raise UserError(f"--start {x:g} {y:g}: outside the flyable zone x {list(zone.x_m)}, y {list(zone.y_m)} m")
    mocap_out = None
    join = getattr(args, "natnet_join", None)
    if args.natnet_out is not None and join is not None:
        raise UserError("--natnet-out and --natnet-join: serve the lab's Optitrack, or join another emulator's, "
                        "not both")
    body_id, body_name = getattr(args, "natnet_body_id", None), getattr(args, "natnet_body_name", None)
    if body_id is not None and body_id < 0:
        raise UserError(f"--natnet-body-id must be >= 0 (got {body_id})")
    if args.natnet_out is None and join is None and (body_id is not None or body_name):
        raise UserError("--natnet-body-id/--natnet-body-name name the rigid body of --natnet-out or --natnet-join")
    if args.natnet_out is not None or join is not None:
        from backend.emulator.natnet_out import natnet_out, rigid_body
        from backend.natnet.config import load_natnet_config
        from sim.flight import log_columns
        cfg = load_natnet_config(args.natnet_config)
        try:
            # the onboard model's row: the vehicle file's (its rotors shift the truth columns NatNet streams)
            mocap_out = natnet_out(join or args.natnet_out, cfg, sim, log_columns(sim.vehicle.n_rotors),
                                   args.seed, args.rate_factor, args.natnet_multicast,
                                   rigid_body(cfg, body_id, body_name), join is not None)
        except (ValueError, OSError) as e:
            raise UserError(str(e)) from None
    try:
        emu = Emulator(role, uri, link, sim, gains, seed=args.seed, rate_factor=args.rate_factor,
                       record_path=args.record, start_position=tuple(args.start), mocap_out=mocap_out, zone=zone)
    except BaseException:
        if mocap_out:
            mocap_out.close()
        raise
    try:
        emu.start()
    except LinkError as e:
        emu.close()
        raise UserError(str(e)) from None
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        print(json.dumps({"event": "started", "emulated": True, "role": role, "uri": uri, "port": emu.port,
                          "layout": link.name, "byte_order": link.byte_order, "seed": args.seed,
                          "rate_factor": args.rate_factor,
                          "natnet_port": mocap_out.server.port if mocap_out else None}), flush=True)
        summary = emu.run(args.duration, stop, status=lambda s: print(s, file=sys.stderr, flush=True),
                          status_every_s=args.status_every)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        emu.close()
    print(json.dumps({"event": "stopped", **summary}), flush=True)
    return 0
