"""The campaign file (`configs/campaigns/*.yaml`): which flights, varied how, and what to do with each.

    name: smoke
    action: fly_and_diagnose          # or fly
    missions: [hover]                 # mission names or files (sim/mission.py), crossed with every group
    vehicles: [configs/vehicle/qball_x4.yaml]   # vehicle files; default the Qball-X4 of configs/sim/default.yaml
    groups:
      - name: weak_rotor
        fixed: {duration_s: 20}
        vary:
          effect_size.motor_gain_mismatch: {values: [0.5, 1.0]}
          sim.sensors.imu.accel_noise_std_m_s2: {range: [0.02, 0.08]}
        design: {kind: sobol, samples: 8, seed: 1}      # grid | random | sobol | latin_hypercube
        replicates: 2                                    # seeds seed, seed + 1, ... per design point

A parameter is named by a path (PATH_HELP).  A grid crosses every `values` list; the other designs draw
`samples` points in the unit cube (numpy's generator, or scipy.stats.qmc Sobol / Latin hypercube, seeded)
and map each coordinate to its `range` (or to one of its `values`).  Every flight is a flat dict of its
inputs; its id is a hash of those inputs, the action and the mission and vehicle files' contents, so
the same flight has the same id in every run (resume) and an edited vehicle file gives new flights.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import math
from functools import lru_cache
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from sim.config import ConfigError, _Strict, read_yaml, validate
from sim.effects import REGISTRY

MAX_FLIGHTS = 100_000        # a campaign's expansion is held in memory in the driver (a few hundred bytes each)
MAX_VALUES = 10_000
MAX_REPLICATES = 10_000
MAX_SEED = 2**31 - 1
SPECIAL = ("seed", "duration_s", "battery_start_v", "mission", "vehicle")
TEXT_PATHS = ("mission", "vehicle")
PREFIXES = ("effect_size.", "effects.", "gains.", "sim.")
PATH_HELP = ("seed | duration_s | battery_start_v (V at take-off) | mission | vehicle | "
             "effect_size.EFFECT (multiple of the effect's proof case, sim/effects/) | effects.EFFECT.PARAM "
             "(the real vehicle's value) | gains.FIELD.PATH | sim.FIELD.PATH (e.g. sim.sensors.imu.accel_noise_std_m_s2)")


def check_path(path: str) -> None:
    """Raise ValueError unless `path` names a parameter a flight can vary (PATH_HELP)."""
    if path in SPECIAL:
        return
    head, _, rest = path.partition(".")
    if not rest or f"{head}." not in PREFIXES or any(not p for p in rest.split(".")):
        raise ValueError(f"'{path}' is not a parameter; one of: {PATH_HELP}")
    if head in ("effect_size", "effects"):
        effect = rest.split(".")[0]
        if effect not in REGISTRY:
            raise ValueError(f"'{path}': no effect '{effect}'; known: {', '.join(REGISTRY)}")
        if head == "effect_size" and "." in rest or head == "effects" and rest.count(".") != 1:
            raise ValueError(f"'{path}': write effect_size.EFFECT or effects.EFFECT.PARAM")


class Vary(_Strict):
    """How one parameter varies: a list of values, or a range [lo, hi] for the sampled designs."""

    values: list[float | str] | None = Field(None, min_length=1, max_length=MAX_VALUES)
    range: tuple[float, float] | None = None
    integer: bool = Field(False, description="round sampled values to integers (seeds)")

    @model_validator(mode="after")
    def _one(self):
        if (self.values is None) == (self.range is None):
            raise ValueError("give either 'values' or 'range'")
        if self.range is not None and not self.range[0] < self.range[1]:
            raise ValueError(f"range: lo {self.range[0]} must be below hi {self.range[1]}")
        return self


class Design(_Strict):
    kind: Literal["grid", "random", "sobol", "latin_hypercube"] = "grid"
    samples: int | None = Field(None, ge=1, le=MAX_FLIGHTS, description="points of a random, Sobol or LHS design")
    seed: int = Field(0, ge=0, le=MAX_SEED, description="seed of the design's generator")

    @model_validator(mode="after")
    def _samples(self):
        if self.kind == "grid" and self.samples is not None:
            raise ValueError("samples: a grid has one point per combination of values; no samples")
        if self.kind != "grid" and self.samples is None:
            raise ValueError(f"samples: a {self.kind} design needs its number of points")
        if self.kind == "sobol" and self.samples & (self.samples - 1):
            raise ValueError(f"samples: a Sobol design keeps its balance with a power of 2 points, not {self.samples}")
        return self


class Group(_Strict):
    name: str = Field(pattern=r"^[A-Za-z0-9_.-]{1,64}$")
    missions: list[str] | None = Field(None, min_length=1, description="default: the campaign's")
    vehicles: list[str | None] | None = Field(None, min_length=1, description="default: the campaign's")
    fixed: dict[str, float | str] = Field(default_factory=dict)
    vary: dict[str, Vary] = Field(default_factory=dict)
    design: Design = Design()
    replicates: int = Field(1, ge=1, le=MAX_REPLICATES, description="seeds per design point")

    @model_validator(mode="after")
    def _paths(self):
        for where, paths in (("fixed", self.fixed), ("vary", self.vary)):
            for p in paths:
                try:
                    check_path(p)
                except ValueError as e:
                    raise ValueError(f"{where}.{p}: {e}") from None
        for p, v in self.fixed.items():
            if (p in TEXT_PATHS) != isinstance(v, str):
                raise ValueError(f"fixed.{p}: {'a file or name' if p in TEXT_PATHS else 'a number'} expected, got {v!r}")
        for p, v in self.vary.items():
            if p in self.fixed:
                raise ValueError(f"vary.{p}: also in fixed")
            if p in TEXT_PATHS and v.values is None:
                raise ValueError(f"vary.{p}: give a list of values, not a range")
            if v.values is not None and any(isinstance(x, str) != (p in TEXT_PATHS) for x in v.values):
                raise ValueError(f"vary.{p}: values must all be {'names' if p in TEXT_PATHS else 'numbers'}")
            if self.design.kind == "grid" and v.values is None:
                raise ValueError(f"vary.{p}: a grid design needs 'values'")
        if "seed" in self.vary and self.replicates > 1:
            raise ValueError("replicates: seeds are varied already (vary.seed)")
        if ("mission" in self.vary or "mission" in self.fixed) and self.missions is not None:
            raise ValueError("missions: also given as a parameter 'mission'")
        return self


class Campaign(_Strict):
    name: str = Field(pattern=r"^[A-Za-z0-9_.-]{1,64}$")
    description: str = ""
    action: Literal["fly", "fly_and_diagnose"]
    missions: list[str] = Field(default_factory=lambda: ["hover"], min_length=1)
    vehicles: list[str | None] = Field(default_factory=lambda: [None], min_length=1,
                                       description="vehicle files (null: configs/sim/default.yaml)")
    groups: list[Group] = Field(min_length=1)
    chunk_flights: int = Field(32, ge=1, le=4096, description="fly-only flights per worker task (one fleet)")

    @model_validator(mode="after")
    def _unique(self):
        names = [g.name for g in self.groups]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"groups: name '{dup[0]}' given twice")
        return self


def load_campaign(path: str | Path) -> Campaign:
    return validate(Campaign, read_yaml(path), path)


# ------------------------------------------------------------------------------------------ expansion
def _unit_points(design: Design, dims: int) -> np.ndarray:
    """design.samples points in [0, 1)^dims from the design's seeded generator."""
    n = design.samples
    if dims == 0:
        return np.zeros((n, 0))
    if design.kind == "random":
        return np.random.default_rng(design.seed).random((n, dims))
    from scipy.stats import qmc

    sampler = (qmc.Sobol(dims, scramble=True, seed=design.seed) if design.kind == "sobol"
               else qmc.LatinHypercube(dims, seed=design.seed))
    return sampler.random(n)


def _number(v, integer: bool = False):
    """Values as the table and the flight id see them: ints for seeds, floats to 12 significant digits."""
    if isinstance(v, str):
        return v
    return int(round(v)) if integer else float(f"{float(v):.12g}")


def design_points(group: Group) -> list[dict]:
    """The group's points: {path: value} for each combination (grid) or sample (other designs)."""
    paths = list(group.vary)
    if group.design.kind == "grid":
        return [{p: _number(x, p == "seed" or group.vary[p].integer) for p, x in zip(paths, combo)}
                for combo in itertools.product(*(group.vary[p].values for p in paths))]
    u = _unit_points(group.design, len(paths))
    out = []
    for row in u:
        pt = {}
        for p, x in zip(paths, row):
            v = group.vary[p]
            integer = v.integer or p == "seed"
            if v.values is not None:
                pt[p] = _number(v.values[min(int(x * len(v.values)), len(v.values) - 1)], integer)
            else:
                lo, hi = v.range
                pt[p] = _number(lo + x * (hi - lo), integer)
        out.append(pt)
    return out


@lru_cache(maxsize=64)
def _digest(path: str) -> str:
    return hashlib.sha1(Path(path).read_bytes()).hexdigest()[:16]


def _source_digest(kind: str, name: str | None) -> str:
    """Content hash of a mission or vehicle file (so an edited file gives new flight ids)."""
    from sim.config import CONFIG_DIR
    from sim.mission import resolve_mission_path

    if kind == "mission":
        return _digest(str(resolve_mission_path(name)))
    return _digest(str(name if name else CONFIG_DIR / "vehicle" / "qball_x4.yaml"))


def flight_id(inputs: dict, action: str) -> str:
    """A stable id of one flight: its inputs, the action, and the contents of the files it reads."""
    try:
        files = {"mission": _source_digest("mission", inputs["mission"]),
                 "vehicle": _source_digest("vehicle", inputs["vehicle"] or None)}
    except OSError as e:
        raise ConfigError(f"{getattr(e, 'filename', '')}: cannot read: {e.strerror or e}") from None
    text = json.dumps({"inputs": inputs, "action": action, "files": files}, sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


def expand(c: Campaign) -> list[dict]:
    """Every flight of the campaign: its inputs (flat, JSON-safe) with `flight_id`, in a fixed order."""
    flights = []
    for g in c.groups:
        missions = [g.fixed["mission"]] if "mission" in g.fixed else g.missions or c.missions
        vehicles = [g.fixed["vehicle"]] if "vehicle" in g.fixed else g.vehicles or c.vehicles
        points = design_points(g)
        count = len(points) * len(missions) * len(vehicles) * g.replicates
        if len(flights) + count > MAX_FLIGHTS:
            raise ConfigError(f"groups.{g.name}: the campaign would fly more than {MAX_FLIGHTS} flights")
        for m, v, pt, r in itertools.product(missions, vehicles, points, range(g.replicates)):
            inputs = {"group": g.name, "mission": m, "vehicle": v or ""}
            inputs.update({p: _number(x, p == "seed") for p, x in g.fixed.items() if p not in TEXT_PATHS})
            inputs.update(pt)
            inputs["seed"] = int(inputs.get("seed", 0)) + r
            if not 0 <= inputs["seed"] <= MAX_SEED:
                raise ConfigError(f"groups.{g.name}: seed {inputs['seed']} outside 0..{MAX_SEED}")
            inputs["flight_id"] = flight_id(inputs, c.action)
            flights.append(inputs)
    ids = [f["flight_id"] for f in flights]
    if len(set(ids)) != len(ids):
        dup = next(f for f in flights if ids.count(f["flight_id"]) > 1)
        raise ConfigError(f"group '{dup['group']}': the same flight twice ({_describe(dup)}); "
                          "vary the seed or drop the repeat")
    return flights


def _describe(inputs: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in inputs.items() if k not in ("flight_id", "group"))


def param_columns(flights: list[dict]) -> list[str]:
    """The input columns of the table, in first-seen order."""
    seen: dict[str, None] = {}
    for f in flights:
        for k in f:
            seen.setdefault(k, None)
    return list(seen)


def is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
