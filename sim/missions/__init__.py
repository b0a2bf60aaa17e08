"""The registry of mission kinds: one module per kind in this package (sim/missions/base.py `MissionKind`).

Each module defines `KIND`: its file format, zone check, what arming needs, its
planner hook, how `qball sim` flies it, its `.plan` mapping and the console's
view hints.  The station (store, interlocks, arming, the routes, the console),
`qball sim` and `qball mission` ask this registry instead of naming kinds, so a
new kind is one new module here, plus its test (docs/extending/mission-kind.md).
Found by import, as the effects are (sim/effects/__init__.py).
"""
from __future__ import annotations

from typing import Any

from sim.missions.base import MissionKind, PlanError, describe
from sim.missions.qgc_plan import FRAME_LOCAL_NED, FRAMES
from sim.registry import discover

_SKIP = {"base", "qgc_plan"}    # the kind's base class; the .plan format the kinds map to


def _discover() -> dict[str, MissionKind]:
    return discover(__name__, __path__, "KIND", MissionKind, _SKIP, order=lambda k: (k.order, k.name))


REGISTRY: dict[str, MissionKind] = _discover()


def register(kind: MissionKind) -> MissionKind:
    """Add a kind defined elsewhere (a test's, a plug-in's); its name must be new."""
    if kind.name in REGISTRY:
        raise ValueError(f"mission kind '{kind.name}' is already registered")
    REGISTRY[kind.name] = kind
    return kind


def unregister(name: str) -> None:
    REGISTRY.pop(name, None)


def default_kind() -> MissionKind:
    return next(k for k in REGISTRY.values() if k.default)


def names() -> list[str]:
    return list(REGISTRY)


class UnknownKind(ValueError):
    """A document's `kind:` that no module declares; the message lists the kinds there are."""


def kind_named(name) -> MissionKind:
    if name is None:
        return default_kind()
    kind = REGISTRY.get(name) if isinstance(name, str) else None
    if kind is None:
        raise UnknownKind(f"{str(name)[:40]!r} is not one of: {', '.join(REGISTRY)}")
    return kind


def kind_of(doc_or_mission) -> MissionKind:
    """The kind of a mission document (a mapping; no `kind:` is the default kind) or of a validated mission."""
    if isinstance(doc_or_mission, dict):
        return kind_named(doc_or_mission.get("kind"))
    return kind_named(getattr(doc_or_mission, "kind", None))


def is_kind(doc: dict, kind: MissionKind) -> bool:
    """Whether the document is of this kind (no `kind:`: the default kind's); an unknown kind is not."""
    try:
        return kind_of(doc) is kind
    except UnknownKind:
        return False


def kinds() -> list[dict]:
    """Every kind with its view hints, in order (what `GET /api/mission-kinds` answers)."""
    return [describe(k) for k in REGISTRY.values()]


__all__ = ["REGISTRY", "MissionKind", "UnknownKind", "default_kind", "is_kind", "kind_named", "kind_of", "kinds", "names",
           "register", "unregister"]


# ---------------------------------------------------------------- QGroundControl .plan, by kind
def plan_kind(plan: Any):
    """The mission kind a parsed .plan reads as: its `qball.kind`, else the first kind claiming it, else the default."""
    extra = plan.get("qball") if isinstance(plan, dict) and isinstance(plan.get("qball"), dict) else {}
    if "kind" in extra:
        try:
            return kind_named(extra["kind"])
        except UnknownKind as e:
            raise PlanError(f"qball.kind: {e}") from None
    if isinstance(plan, dict):
        for kind in REGISTRY.values():
            if kind.claims_plan(plan):
                return kind
    return default_kind()

def convert_plan(plan: Any, name: str, duration_s: float | None = None, origin=None) -> tuple[dict, list[str]]:
    """(mission document of the plan's kind, notes naming each dropped item); raises PlanError (one line
    naming the item and the field) for what the lab cannot fly as written."""
    return plan_kind(plan).from_plan(plan, name, duration_s, origin)

def plan_to_mission(plan: Any, name: str, duration_s: float | None = None, origin=None) -> dict:
    """A waypoint-mission document (configs/missions layout) from a parsed .plan; raises PlanError.

    Dropped items (DO_* commands) are dropped silently here: `convert_plan` names them."""
    return convert_plan(plan, name, duration_s, origin)[0]

def mission_to_plan(mission: dict, frame: int = FRAME_LOCAL_NED) -> dict:
    """A QGroundControl plan of a mission document, as its kind maps it (PlanError: the kind's reason if not)."""
    if frame not in FRAMES:
        raise PlanError(f"frame: {frame} is not a local frame (1 LOCAL_NED or 4 LOCAL_ENU)")
    try:
        kind = kind_of(mission)
    except UnknownKind as e:
        raise PlanError(f"kind: {e}") from None
    return kind.to_plan(mission, frame)
