"""Many closed-loop flights at once: what a campaign worker calls (`fly_specs`).

A `FlightSpec` names one flight: the waypoint mission, the vehicle, gains and
effect overrides, sensor-noise scale, wind, battery state of charge and seed.
`fly_specs` flies a list of them and returns one metrics dict per flight; it is
pure (no files written, nothing printed) so a Dask task can call it as is.
"""
from __future__ import annotations

import math
from typing import Any


from pydantic import Field, field_validator

from sim.lockstep import Lockstep
from sim.config import SimConfig, apply_overrides, load_sim_config, merge_patch
from sim.control.gains import GainsConfig, gains_for
from sim.effects import REGISTRY
from sim.guidance.waypoints import load_fsm_config
from sim.mission import MAX_TIME_S, WaypointMission, load_waypoint_mission, mission_configs
from sim.recording import Recording
from sim.scenario import mission_flight, recording_meta
from sim.schema import Strict


LOCKSTEP_MAX_VEHICLES = 1000      # vehicles stacked in one lockstep batch: a few MB of arrays, and the benchmark's largest N
LOCKSTEP_MAX_LOG_ROWS = 250_000   # kept log rows per lockstep batch (about 130 MB): some 20 full-rate 60 s recordings


class WindSpec(Strict):
    """A steady horizontal force in W with optional gusts (the `wind` effect's config)."""

    fx_n: float = 0.0
    fy_n: float = 0.0
    gust_std_n: float = Field(0.0, ge=0)
    gust_time_constant_s: float = Field(1.0, gt=0)


class FlightSpec(Strict):
    """One flight of a campaign.  Everything not named here is the vehicle's and mission's own."""

    mission: str | WaypointMission = Field(description="a waypoint mission: name under configs/missions/, "
                                           "a YAML/JSON file, or the mission itself")
    vehicle: str | None = Field(None, description="vehicle file (configs/vehicle/*.yaml); None: the default config's")
    sim: SimConfig | None = Field(None, description="a whole simulator config (replaces `vehicle`)")
    sim_overrides: dict[str, Any] = Field(default_factory=dict, description="nested patch of the SimConfig")
    gains_overrides: dict[str, Any] = Field(default_factory=dict, description="nested patch of the GainsConfig")
    effects: dict[str, dict[str, float]] = Field(
        default_factory=dict, description="hidden-physics effects switched on, by registry name (sim/effects/), "
        "with the effect's parameters as the diagnosis names them, e.g. {'motor_gain_mismatch': {'d3': -0.07}}")
    noise_scale: float = Field(1.0, ge=0, le=100, description="multiplies every sensor noise std")
    wind: WindSpec | None = None
    battery_soc: float = Field(1.0, gt=0, le=1, description="state of charge at take-off, 1 = full")
    seed: int = Field(0, ge=0, description="the flight's noise stream")
    record_every: int = Field(0, ge=0, le=10_000, description="keep every k-th log row as a recording "
                              "(1 = full rate, what diagnosis needs); 0 = metrics only")

    @field_validator("effects")
    @classmethod
    def _known_effects(cls, v):
        for name in v:
            if name not in REGISTRY or REGISTRY[name].config is None:
                known = ", ".join(n for n, e in REGISTRY.items() if e.config is not None)
                raise ValueError(f"unknown effect '{name}' (known: {known})")
        return v


def fly_specs(specs: list[FlightSpec], duration_s: float | None = None) -> list[dict]:
    """Fly every spec (closed loop: sensors, flight software, plant) and return one metrics dict per spec, in order.

    A flight whose vehicle has landed (or aborted) and rests on the floor stops early: it costs nothing
    more.  Flight i is the flight `Flight` gives with the same configs and seed, flown alone.

    Parameters
    ----------
    specs : list of FlightSpec
        The flights, flown together in lockstep (one compiled call per tick for all of them).
    duration_s : float, optional
        Simulated seconds per flight; None flies each mission's own `duration_s`.

    Returns
    -------
    list of dict
        One per spec, in order; times in s from the start of the flight, W frame, SI units:

        - `mission` (str), `seed` (int), `vehicle` (str: the airframe's name)
        - `duration_s`: the flight's planned length; `flown_s`: simulated until it stopped (<= duration_s)
        - `max_cross_track_error_m`, `rms_cross_track_error_m`: the motion-capture ground track's distance
          from the commanded path, from the first waypoint reached, while flying (as sim/scenario.py
          `mission_metrics`); None for a mission without horizontal moves
        - `final_fsm_state` (int, sim/guidance/waypoints.py ST_*), `final_state` (its name),
          `land_reason` ('' if none)
        - `waypoint_arrival_s`: list, per waypoint, of the first time the vehicle hovered at it (None: never)
        - `all_waypoints_reached` (bool)
        - `max_tilt_deg`: largest true tilt from vertical while the motors ran, deg
        - `max_height_m`: largest true height, m
        - `final_position_m` [x, y, z], `final_speed_m_s`, `final_battery_v` (true pack voltage), `energy_used_j`
        - `recording`: a sim.recording.Recording of every `record_every`-th log row (only when record_every > 0)

    Raises
    ------
    ValueError
        `duration_s` outside (0, MAX_TIME_S] s, or an effect override with an unknown parameter; the
        message names the field.
    """
    if duration_s is not None and not 0 < duration_s <= MAX_TIME_S:
        raise ValueError(f"duration_s: {duration_s} is not in (0, {MAX_TIME_S:g}] s")
    cache: dict = {}
    resolved = [resolve(s, cache) for s in specs]
    fsm = load_fsm_config()
    out: list[dict | None] = [None] * len(specs)
    for idx in _lockstep_groups(specs, resolved, duration_s):
        flights, n_ticks, events = [], [], []
        for i in idx:
            mission, sim, gains = resolved[i]
            f = mission_flight(mission, sim, gains, specs[i].seed, specs[i].battery_soc, fsm)
            phases = mission.throttle_phases(_duration(mission, duration_s), f.dt)
            flights.append(f)
            n_ticks.append(sum(n for n, _ in phases))
            events.append([(sum(n for n, _ in phases[:k]), "throttle", thr) for k, (_, thr) in enumerate(phases)])
        batch = Lockstep(flights, n_ticks, events, [resolved[i][0].ground_path() for i in idx],
                      [specs[i].record_every for i in idx])
        batch.run()
        for j, i in enumerate(idx):
            mission, sim, gains = resolved[i]
            m = {"mission": mission.name, "seed": specs[i].seed, "vehicle": sim.vehicle.name,
                 "duration_s": n_ticks[j] * float(batch.dt[j]), **batch.metrics(j)}
            if specs[i].record_every:
                m["recording"] = Recording.from_array(batch.columns, batch.log(j),
                                                      recording_meta(mission, sim, gains, specs[i].seed))
            out[i] = m
    return out


def _duration(mission: WaypointMission, duration_s: float | None) -> float:
    return duration_s if duration_s is not None else mission.duration_s


def _lockstep_groups(specs, resolved, duration_s) -> list[list[int]]:
    """The specs' indices split into lockstep groups: one rotor count each (the stacked arrays share their shapes),
    at most LOCKSTEP_MAX_VEHICLES vehicles and LOCKSTEP_MAX_LOG_ROWS kept log rows (bounded memory)."""
    out: list[list[int]] = []
    by_rotors: dict[int, list[int]] = {}
    for i, (_, sim, _) in enumerate(resolved):
        by_rotors.setdefault(sim.vehicle.n_rotors, []).append(i)
    for idx in by_rotors.values():
        cur: list[int] = []
        rows = 0
        for i in idx:
            mission, sim, _ = resolved[i]
            k = specs[i].record_every
            r = math.ceil(_duration(mission, duration_s) / sim.settings.dt_s / k) if k else 0
            if cur and (len(cur) >= LOCKSTEP_MAX_VEHICLES or rows + r > LOCKSTEP_MAX_LOG_ROWS):
                out.append(cur)
                cur, rows = [], 0
            cur.append(i)
            rows += r
        out.append(cur)
    return out


def resolve(spec: FlightSpec, cache: dict | None = None) -> tuple[WaypointMission, SimConfig, GainsConfig]:
    """The spec's mission and its final simulator and gains configs (mission overrides applied last).

    cache: a dict kept across calls so that files shared by many specs (missions, vehicles, gains) are
    read once."""
    cache = {} if cache is None else cache

    def once(key, load):
        if key not in cache:
            cache[key] = load()
        return cache[key]

    # specs that differ only in what the Flight takes directly (seed, battery, recording) share their configs
    key = ("resolved", spec.model_dump_json(exclude={"seed", "battery_soc", "record_every"}))
    if key in cache:
        return cache[key]
    mission = spec.mission if isinstance(spec.mission, WaypointMission) else \
        once(("mission", spec.mission), lambda: load_waypoint_mission(spec.mission))
    sim = spec.sim or once(("vehicle", spec.vehicle), lambda: load_sim_config(vehicle=spec.vehicle))
    patch: dict = {}
    for name, values in spec.effects.items():
        patch = merge_patch(patch, REGISTRY[name].to_patch(_with_nominal(name, values, sim), sim))
    if spec.wind is not None:
        patch = merge_patch(patch, {"environment": {"wind": {"enabled": True, **spec.wind.model_dump()}}})
    if spec.noise_scale != 1.0:
        patch = merge_patch(patch, {"sensors": _scaled_noise(sim, spec.noise_scale)})
    sim = apply_overrides(sim, merge_patch(patch, spec.sim_overrides), "flight spec")
    base_gains = once(("gains", sim.vehicle.gains_file), lambda: gains_for(sim.vehicle))
    gains = apply_overrides(base_gains, spec.gains_overrides, "flight spec gains_overrides")
    cache[key] = (mission, *mission_configs(mission, sim, gains))
    return cache[key]


def _with_nominal(name: str, values: dict[str, float], sim: SimConfig) -> dict[str, float]:
    """The effect's parameters, the ones not given at their nominal value; an unknown parameter is refused."""
    params = {p.name: p.nominal for p in REGISTRY[name].params(sim)}
    unknown = set(values) - set(params)
    if unknown:
        raise ValueError(f"effects.{name}: unknown parameter(s) {', '.join(sorted(unknown))} "
                         f"(it has {', '.join(params)})")
    return {**params, **values}


def _scaled_noise(sim: SimConfig, k: float) -> dict:
    """A sensors patch with every noise std (the fields named *noise*) multiplied by k."""
    out: dict = {}
    for section, model in sim.sensors:
        if isinstance(model, Strict):
            fields = {f: v * k for f, v in model if "noise" in f and isinstance(v, float)}
            if fields:
                out[section] = fields
    return out
