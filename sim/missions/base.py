"""What a mission kind declares (`MissionKind`), and the zone checks every kind builds on.

A mission kind is everything the station and the simulator need to know about one
`kind:` of mission file (configs/missions/*.yaml, an upload, a .plan):

- its file format: a pydantic `model` (and `default`: a document without `kind:`
  is of this kind);
- `zone_errors`: every place it would send the vehicle outside the lab's flyable
  zone (pydantic-style entries: loc, msg, type);
- `station_errors`: what else the station refuses of it before it is stored;
- what arming needs: `flies` says how the vehicle flies it, "waypoints" (the
  state machine's list: `waypoints(m)`, from `start_position(m)`, with the
  mission's `overrides(m)`) or "reference" (the state machine takes off to the
  plan's start and hovers `hover_before_s`, then the guidance follows a sampled
  reference: `plan(m, vehicle)`, re-planned in flight only when `replans`);
- its planner hook, `plan(m, vehicle)`: the IDVD optimiser, or a closed-form
  reference (an orbit); waypoint kinds have none;
- how `qball sim` flies it: `fly(m, path, out, ...)` -> metrics;
- its QGroundControl `.plan` mapping both ways (`to_plan`, `from_plan`,
  `claims_plan`), or `no_plan`: the reason it does not map;
- the console's view hints (`view`): what the map and the 3D view draw of it.

A kind is one module in sim/missions/ defining `KIND` (an instance of a subclass
of `MissionKind`) named after its file; sim/missions/__init__.py finds it.  A
planned kind's `plan` returns an object with `feasible`, `plans`, `to_dict()`
and `references()` (sim/planning/mission.py `PlanResult` is one); each plan
has `reference` (sim/planning/trajectory.py `Reference`), `t_offset_s` and a
`problem` with `name`, `start` ((4, 3) position, velocity, acceleration, jerk
at the start, W) and `heading_rad`.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar, Literal

#: what the console's map and 3D view can draw of a mission (docs/spec/console.md)
VIEW_LAYERS = ("waypoints", "plan", "obstacles", "circle")


class PlanError(ValueError):
    """A .plan that does not map to a lab mission; the message is one line naming item and field."""



def zone_error(loc, msg: str) -> dict:
    return {"loc": list(loc), "msg": msg, "type": "value_error"}


def max_height_m(zone, fsm) -> float:
    """The highest set-point allowed: the zone's, or the state machine's clamp if lower."""
    return min(zone.height_m[1], fsm.height_limits_m[1]) if fsm is not None else zone.height_m[1]


def point_errors(loc, x: float, y: float, h: float, zone, hmax: float, what: str) -> list[dict]:
    """A point (x, y, height) in W against the zone (backend/settings.py `Zone`: x_m, y_m, height_m ranges).

    what "waypoint": the entries name the fields x_m, y_m, height_m under loc; else the indices 0, 1, 2."""
    errors = []
    if not zone.x_m[0] <= x <= zone.x_m[1]:
        errors.append(zone_error([*loc, 0] if what != "waypoint" else [*loc, "x_m"],
                                 f"{x} m is outside the flyable zone x {list(zone.x_m)} m"))
    if not zone.y_m[0] <= y <= zone.y_m[1]:
        errors.append(zone_error([*loc, 1] if what != "waypoint" else [*loc, "y_m"],
                                 f"{y} m is outside the flyable zone y {list(zone.y_m)} m"))
    if not zone.height_m[0] <= h <= hmax:
        errors.append(zone_error([*loc, 2] if what != "waypoint" else [*loc, "height_m"],
                                 f"{h} m is outside the allowed height {zone.height_m[0]}..{hmax} m"))
    return errors


class MissionKind:
    """One kind of mission: subclass it in sim/missions/<name>.py and set `KIND = YourKind()`."""

    name: ClassVar[str]                    # the `kind:` value, and the module's file name
    title: ClassVar[str]                   # in words, for the console ("waypoints", "IDVD plan", "orbit")
    order: ClassVar[int] = 100             # place in listings
    default: ClassVar[bool] = False        # a document without `kind:` is of this kind (exactly one kind)
    flies: ClassVar[Literal["waypoints", "reference"]]
    replans: ClassVar[bool] = False        # a reference kind re-planned in flight (IDVD's update switch)
    view: ClassVar[tuple[str, ...]] = ()   # VIEW_LAYERS the console draws for it
    no_plan: ClassVar[str | None] = None   # why it has no .plan mapping (None: to_plan/from_plan map it)

    # ---- the file format
    @property
    def model(self):
        """The pydantic model of the file (a property so a kind can import its model lazily)."""
        raise NotImplementedError

    def summary(self, doc: dict) -> str:
        """A few words for the mission list (the console's selector), from the stored document."""
        return self.title

    # ---- the station's checks
    def zone_errors(self, m, zone, fsm=None) -> list[dict]:
        raise NotImplementedError

    def station_errors(self, m) -> list[dict]:
        """What the station refuses beyond the model and the zone (e.g. a sweep it cannot fly)."""
        return []

    def vehicle_errors(self, m, vehicle) -> list[dict]:
        """What the vehicle (sim/config.py VehicleConfig) cannot fly of it (e.g. a speed beyond its tilt limit)."""
        return []

    def overrides(self, m) -> tuple[dict, dict]:
        """(sim_overrides, gains_overrides) this mission flies with (checked like a gains change)."""
        return {}, {}

    # ---- arming
    def start_position(self, m) -> tuple[float, float, float]:
        return 0.0, 0.0, 0.0

    def waypoints(self, m) -> list:
        """The state machine's list (sim/guidance/waypoints.py `Waypoint`) of a "waypoints" kind."""
        raise NotImplementedError

    def plan(self, m, vehicle):
        """The planned references of a "reference" kind for this vehicle (sim/config.py VehicleConfig)."""
        raise NotImplementedError

    # ---- the simulator
    def load(self, path: Path):
        """The validated mission of a file (ConfigError naming file, field and reason)."""
        from sim.config import read_yaml, validate
        return validate(self.model, read_yaml(path), path)

    def fly(self, m, path: Path, out: Path, *, seed: int, sim, gains, duration_s: float | None = None,
            follower: str = "pid", figures: bool = True) -> dict:
        """What `qball sim` runs: fly it, write out/recording.csv, out/metrics.json (and figures); the metrics."""
        raise NotImplementedError

    # ---- QGroundControl .plan
    def claims_plan(self, plan: dict) -> bool:
        """Whether a .plan without a `qball.kind` reads as this kind (e.g. it holds this kind's command)."""
        return False

    def to_plan(self, doc: dict, frame: int) -> dict:
        raise PlanError(f"kind: '{self.name}' does not map to a .plan: {self.no_plan}")

    def from_plan(self, plan: dict, name: str, duration_s: float | None, origin) -> tuple[dict, list[str]]:
        raise PlanError(f"kind: '{self.name}' does not map from a .plan: {self.no_plan}")

    # ---- the console
    def view_hints(self) -> dict:
        return {"title": self.title, "draws": list(self.view), "flies": self.flies,
                "plan_file": self.no_plan is None, **({"no_plan": self.no_plan} if self.no_plan else {})}

    def shapes(self, doc: dict) -> dict:
        """Extra shapes the map draws for a stored mission (e.g. {"circle": {...}}); {} for none."""
        return {}


def describe(kind: MissionKind) -> dict[str, Any]:
    """The kind as `GET /api/mission-kinds` lists it."""
    return {"name": kind.name, "default": kind.default, **kind.view_hints()}

