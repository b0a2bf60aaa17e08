"""Files the server keeps under its data folder: missions, gain presets, recordings.

Names are checked (letters, digits, `-`, `_`, `.`) so a request can never reach
outside its folder.  Missions are validated on upload against their schema,
the vehicle's command limits and the lab's flyable zone; a violation is a
`MissionRejected` carrying pydantic-style error entries (loc, msg), which the
API returns as a 422.
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from backend.settings import Zone
from sim.guidance.waypoints import FsmConfig
from sim.mission import WaypointMission

NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,99}$")


class MissionRejected(ValueError):
    def __init__(self, errors: list[dict]):
        super().__init__("; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in errors))
        self.errors = errors


def check_name(name: str, what: str = "name") -> str:
    if not NAME_RE.match(name) or ".." in name:
        raise ValueError(f"{what} '{name}': use letters, digits, '-', '_' and '.', at most 100 characters")
    return name


def _err(loc, msg):
    return {"loc": list(loc), "msg": msg, "type": "value_error"}


def validate_mission(data: Any, zone: Zone, fsm: FsmConfig):
    """A WaypointMission or an IDVD mission from a parsed JSON/YAML document, with the lab's rules applied."""
    if not isinstance(data, dict):
        raise MissionRejected([_err(["body"], "a mission is a mapping (JSON object / YAML mapping)")])
    kind = data.get("kind", "waypoints")
    if kind == "idvd":
        try:
            from sim.planning import IdvdMission
        except ImportError:
            raise MissionRejected([_err(["kind"], "IDVD missions need the planner, not installed")]) from None
        model = IdvdMission
    elif kind == "waypoints":
        model = WaypointMission
    else:
        raise MissionRejected([_err(["kind"], f"'{kind}' is not one of: waypoints, idvd")])
    try:
        m = model.model_validate(data)
    except ValidationError as e:
        raise MissionRejected([{"loc": list(x["loc"]), "msg": x["msg"].removeprefix("Value error, "),
                                "type": x["type"]} for x in e.errors()]) from None
    check_name(m.name, "name")
    errors = []
    if kind == "waypoints":
        hmax = min(zone.height_m[1], fsm.height_limits_m[1])
        for i, w in enumerate(m.waypoints):
            if not zone.x_m[0] <= w.x_m <= zone.x_m[1]:
                errors.append(_err(["waypoints", i, "x_m"], f"{w.x_m} m is outside the flyable zone x {list(zone.x_m)} m"))
            if not zone.y_m[0] <= w.y_m <= zone.y_m[1]:
                errors.append(_err(["waypoints", i, "y_m"], f"{w.y_m} m is outside the flyable zone y {list(zone.y_m)} m"))
            if not zone.height_m[0] <= w.height_m <= hmax:
                errors.append(_err(["waypoints", i, "height_m"],
                                   f"{w.height_m} m is outside the allowed height {zone.height_m[0]}..{hmax} m"))
            if abs(w.heading_deg) > fsm.heading_limit_deg:
                errors.append(_err(["waypoints", i, "heading_deg"],
                                   f"{w.heading_deg} deg exceeds the heading limit +-{fsm.heading_limit_deg} deg"))
    if errors:
        raise MissionRejected(errors)
    return m


class Folder:
    """A folder of named files with one suffix."""

    def __init__(self, path: Path, suffix: str):
        self.path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)
        self.suffix = suffix

    def file(self, name: str) -> Path:
        check_name(name)
        return self.path / (name if name.endswith(self.suffix) else name + self.suffix)

    def names(self) -> list[str]:
        return sorted(p.name[: -len(self.suffix)] for p in self.path.glob(f"*{self.suffix}"))

    def save(self, name: str, data: dict) -> Path:
        f = self.file(name)
        tmp = f.with_suffix(f.suffix + ".tmp")
        tmp.write_text(yaml.safe_dump(data, sort_keys=False))
        tmp.replace(f)   # atomic: a reader never sees half a file
        return f

    def load(self, name: str) -> dict:
        f = self.file(name)
        if not f.exists():
            raise FileNotFoundError(name)
        return yaml.safe_load(f.read_text())
