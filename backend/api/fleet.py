"""The station's vehicles: each one's state at a glance and the separation between them."""
from __future__ import annotations

from fastapi import APIRouter

from backend.api.deps import StateDep
from backend.fleet import position_of

router = APIRouter(prefix="/api/fleet", tags=["fleet"])


@router.get("")
def fleet(state: StateDep):
    """Every vehicle (the names `?vehicle=` takes) with its state, mission and measured position in W (m),
    and, with two or more, the separation of each pair: now, the minimum since their flights began, the
    contact distance (the two cage radii) and the armed mission's planned minimum."""
    vehicles = []
    for name, s in state.sessions.items():
        snap = s.snapshot() or {}
        p = position_of(snap)
        vehicles.append({"name": name, "kind": s.kind, "airframe": state.sims[name].vehicle.name,
                         "mission": s.mission_name, "recording": s.recording_name,
                         "state": snap.get("fsm_state_name"), "t_s": snap.get("t"),
                         "position_m": None if p is None else [round(float(v), 4) for v in p],
                         "yaw_rad": snap.get("mocap_yaw", snap.get("true_yaw")),
                         "plan_time_s": None if s.feeder is None else s.feeder.tau})
    mon = state.separation
    return {"vehicles": vehicles, "separation": mon.report() if mon else [],
            "mission": mon.mission if mon else None}
