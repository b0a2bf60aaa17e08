"""The registry of mission kinds: one module per kind in this package (sim/missions/base.py `MissionKind`).

Each module defines `KIND`: its file format, zone check, what arming needs, its
planner hook, how `qball sim` flies it, its `.plan` mapping and the console's
view hints.  The station (store, interlocks, arming, the routes, the console),
`qball sim` and `qball mission` ask this registry instead of naming kinds, so a
new kind is one new module here, plus its test (docs/extending/mission-kind.md).
Found by import, as the effects are (sim/effects/__init__.py).
"""
from __future__ import annotations

import importlib
import pkgutil

from sim.missions.base import MissionKind, describe

_SKIP = {"base", "qgc_plan"}    # the kind's base class; the .plan format the kinds map to


def _discover() -> dict[str, MissionKind]:
    found = []
    for m in pkgutil.iter_modules(__path__):
        if m.name in _SKIP or m.name.startswith("_"):
            continue
        mod = importlib.import_module(f"{__name__}.{m.name}")
        kind = getattr(mod, "KIND", None)
        if not isinstance(kind, MissionKind):
            raise ImportError(f"sim/missions/{m.name}.py defines no KIND")
        if kind.name != m.name:
            raise ImportError(f"sim/missions/{m.name}.py declares kind '{kind.name}': name it after its file")
        found.append(kind)
    found.sort(key=lambda k: (k.order, k.name))
    return {k.name: k for k in found}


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
