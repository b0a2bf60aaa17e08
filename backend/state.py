"""What the server holds while it runs: settings, the vehicle session, stores, the operator authority."""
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


def build_state(settings: ServerSettings, sim: SimConfig | None = None, gains: GainsConfig | None = None,
                session: VehicleSession | None = None, seed: int = 0, speed: float = 1.0) -> ServerState:
    """Everything but the threads: call `state.session.start()` to run the loop."""
    sim = sim or load_sim_config()
    gains = gains or gains_for(sim.vehicle)
    fsm = load_fsm_config()
    data = Path(settings.data_dir)
    rec_dir = data / "recordings"
    if session is None:
        session = VehicleSession(sim_vehicle_factory(sim, fsm, seed), gains, rec_dir,
                                 dt=sim.settings.dt_s, record_tail_s=settings.record_tail_s, speed=speed)
    session.min_free_bytes = settings.min_free_bytes
    token = settings.operator_token or secrets.token_urlsafe(18)
    state = ServerState(settings=settings, session=session, authority=ControlAuthority(token, settings.control_lease_s),
                       missions=Folder(data / "missions", ".yaml"), presets=Folder(data / "presets", ".yaml"),
                       recordings_dir=rec_dir, sim=sim, fsm=fsm, token_generated=settings.operator_token is None)
    from backend import interlocks
    interlocks.install(state)
    return state
