"""The station's state from `qball serve`'s command line: settings, the vehicles and their sessions (simulated,
or real over their links with the lab's Optitrack), without starting a thread.

`qball serve` (backend/commands/serve.py) builds its state here, and so does the loop process
(backend/loopproc.py) for the vehicles it flies, from the same command line: both fly the same.
"""
from __future__ import annotations

import sys
from pathlib import Path

from backend.errors import UserError
from backend.commands.common import load_sim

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


def build_state_from_args(args, loop_process: bool | None = False, remote_sessions=None):
    """The station's state as the command line asks (no threads started): the vehicles' sessions here, or, when
    the loops run in a process of their own (loop_process True, or None and the settings' `loop_process`),
    the stand-ins `remote_sessions(args, settings, n, sim, gains, kind)` gives for those of the loop process
    (`backend.loopproc.remote_sessions`), which builds its own with this same function."""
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
        if remote_sessions is None:
            raise ValueError("the loops in a process of their own need remote_sessions (backend.loopproc)")
        given = remote_sessions(args, settings, n, sim, gains, kind)
    elif kind == "qball":
        given = _link_sessions(args, settings, n, sim, gains)
    state = build_state(settings, sim=sim, gains=gains, sessions=given, seed=args.seed, speed=args.speed,
                        vehicles=n)
    if remote:
        host = next(iter(state.sessions.values())).host
        host.on_event = lambda text, level: state.events.add(text, None, None, level)
        state.loop_process = host
    return state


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
