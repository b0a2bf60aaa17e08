"""What the server holds while it runs: settings, the vehicle sessions, stores, the operator authority."""
from __future__ import annotations

import secrets
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from backend.security import ControlAuthority
from backend.session import VehicleSession, sim_vehicle_factory
from backend.settings import ServerSettings
from backend.store import Folder
from sim.config import SimConfig, load_sim_config
from sim.control.gains import GainsConfig, gains_for
from sim.guidance.waypoints import FsmConfig, load_fsm_config


@dataclass
class ServerState:
    """`session` is the first vehicle's: code written for one vehicle keeps working.  `sessions` holds every
    vehicle by name (settings.vehicles order) and `sims` their simulator configs; `scoped(name)` is the
    state as that vehicle's routes see it."""
    settings: ServerSettings
    session: VehicleSession
    authority: ControlAuthority
    missions: Folder
    presets: Folder
    recordings_dir: Path
    sim: SimConfig
    fsm: FsmConfig
    token_generated: bool = False
    last_plan: dict | None = None
    view: Any = None
    extras: dict = field(default_factory=dict)
    sessions: dict[str, VehicleSession] = field(default_factory=dict)
    sims: dict[str, SimConfig] = field(default_factory=dict)
    separation: Any = None        # backend.fleet.SeparationMonitor when there are two or more vehicles
    events: Any = None            # backend.station_log.EventLog: the consoles' message log
    watcher: Any = None           # backend.station_log.StationWatcher: the last minutes of telemetry
    warmup: Any = None            # backend.firstrun.Warmup while a first run compiles the simulator (qball serve)
    loop_process: Any = None      # backend.loopproc.LoopProcess when the loops run in a process of their own

    def __post_init__(self):
        if not self.sessions:
            name = self.session.name or self.settings.vehicles[0].name
            self.session.name = name
            self.sessions = {name: self.session}
        self.sims = {n: self.sims.get(n, self.sim) for n in self.sessions}
        if len(self.sessions) > 1 and self.separation is None:
            from backend.fleet import SeparationMonitor
            self.separation = SeparationMonitor(self.sessions, {n: c.vehicle.radius_m for n, c in self.sims.items()},
                                                self.settings.telemetry_rate_hz)
        from backend.station_log import EventLog, StationWatcher
        if self.events is None:
            self.events = EventLog(self.settings.console.events_kept)
        if self.watcher is None:
            self.watcher = StationWatcher(self)

    @property
    def vehicle_name(self) -> str:
        return self.session.name

    def scoped(self, name: str | None) -> "ServerState":
        """This state with `session` and `sim` of the vehicle `name` (None: the first). KeyError: no such vehicle."""
        if name is None or name == self.session.name:
            return self
        return VehicleScope(self, name, self.sessions[name], self.sims[name])

    def active_recordings(self) -> set[str]:
        """The recordings being written now, of every vehicle (with any still writing their last rows)."""
        return set().union(*(s.recordings_being_written() for s in self.sessions.values()))

    def start(self) -> None:
        """Every vehicle's loop (and the separation monitor)."""
        for s in self.sessions.values():
            s.start()
        if self.separation is not None:
            self.separation.start()
        self.watcher.start()

    def stop(self) -> None:
        self.watcher.stop()
        if self.separation is not None:
            self.separation.stop()
        for s in self.sessions.values():
            s.stop()


class VehicleScope:
    """The server state as one vehicle's routes see it: `session` and `sim` are that vehicle's, everything
    else (settings, stores, authority, view, ...) is the server's, read and written through."""

    def __init__(self, state: ServerState, name: str, session: VehicleSession, sim: SimConfig):
        object.__setattr__(self, "_state", state)
        object.__setattr__(self, "session", session)
        object.__setattr__(self, "sim", sim)

    @property
    def vehicle_name(self) -> str:
        return self.session.name

    def scoped(self, name):
        return self._state.scoped(name)

    def __getattr__(self, key):
        return getattr(self._state, key)

    def __setattr__(self, key, value):
        setattr(self._state, key, value)


def slot_configs(slot, sim: SimConfig, gains: GainsConfig) -> tuple[SimConfig, GainsConfig]:
    """A vehicle slot's simulator config and gains: its vehicle file's, else the station's."""
    v_sim = load_sim_config(vehicle=slot.vehicle_file) if slot.vehicle_file else sim
    return v_sim, (gains if v_sim is sim else gains_for(v_sim.vehicle))


def build_state(settings: ServerSettings, sim: SimConfig | None = None, gains: GainsConfig | None = None,
                session: VehicleSession | None = None, seed: int = 0, speed: float = 1.0,
                vehicles: int = 1, realtime: bool = True,
                sessions: list[tuple[VehicleSession, SimConfig]] | None = None) -> ServerState:
    """Everything but the threads: call `state.start()` to run the loops.

    vehicles: how many of settings.vehicles fly; the first are `sessions` (each with its simulator config:
    the real vehicles, `qball serve --vehicle-kind qball`), or `session` (with `sim`), the rest simulated."""
    sim = sim or load_sim_config()
    gains = gains or gains_for(sim.vehicle)
    fsm = load_fsm_config()
    data = Path(settings.data_dir)
    rec_dir = data / "recordings"
    if not 1 <= vehicles <= len(settings.vehicles):
        raise ValueError(f"vehicles: {vehicles} asked, the server settings name {len(settings.vehicles)} "
                         f"({', '.join(v.name for v in settings.vehicles)}); add entries under `vehicles:`")
    given = list(sessions or ([(session, sim)] if session is not None else []))
    if len(given) > vehicles:
        raise ValueError(f"vehicles: {vehicles} asked, {len(given)} sessions given")
    sessions, sims = {}, {}
    for i, slot in enumerate(settings.vehicles[:vehicles]):
        if i < len(given):
            s, v_sim = given[i]
        else:
            v_sim, v_gains = slot_configs(slot, sim, gains)
            s = VehicleSession(sim_vehicle_factory(v_sim, fsm, seed + i), v_gains, rec_dir, dt=v_sim.settings.dt_s,
                               record_tail_s=settings.record_tail_s, speed=speed, realtime=realtime,
                               home_position=slot.start_position_m)
        s.name = slot.name
        s.tag_recordings = vehicles > 1
        s.min_free_bytes = settings.min_free_bytes
        sessions[slot.name], sims[slot.name] = s, v_sim
    first = next(iter(sessions.values()))
    token = settings.operator_token or secrets.token_urlsafe(18)
    state = ServerState(settings=settings, session=first, authority=ControlAuthority(token, settings.control_lease_s),
                        missions=Folder(data / "missions", ".yaml"), presets=Folder(data / "presets", ".yaml"),
                        recordings_dir=rec_dir, sim=sim, fsm=fsm, token_generated=settings.operator_token is None,
                        sessions=sessions, sims=sims)
    from backend import interlocks
    interlocks.install(state)
    return state
