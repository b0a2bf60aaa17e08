"""What a worker does with a campaign's flights: build each one's FlightSpec from its inputs, fly, diagnose.

`flight_spec(inputs)` is the one place that turns a flight's inputs (spec.py) into what flies: a
`sim.flightspec.FlightSpec` with the mission (its length set), the simulator config with the effects and
`sim.` overrides applied, the `gains.` overrides, the seed and the battery's state of charge.  The driver
calls it once per flight before anything flies, so a bad value is refused up front with the field named;
the workers call it again and fly the specs with `sim.flightspec.fly_specs` (a chunk of fly-only flights is one
fleet stepped together; a diagnosed flight keeps its full-rate recording).

Results are flat rows (one per flight): the inputs, the lockstep batch's metrics (`fly_specs`'s keys; the
airframe's name as `airframe`), and for `fly_and_diagnose` the diagnosis' verdict and findings
(sim/diagnosis/pipeline.py against the vehicle file's nominal model).  A flight that fails becomes a row
with `error`, never a lost batch.
"""
from __future__ import annotations

import json
import time
from functools import lru_cache

from sim.config import ConfigError, SimConfig, apply_overrides, merge_patch
from sim.effects import REGISTRY
from sim.flightspec import FlightSpec, fly_specs
from sim.mission import WaypointMission

FULL_RATE = 1          # record_every of a flight to diagnose: every log row


@lru_cache(maxsize=16)
def _base(vehicle: str) -> SimConfig:
    from sim.config import load_sim_config

    return load_sim_config(vehicle=vehicle or None)


@lru_cache(maxsize=16)
def _mission(name: str) -> WaypointMission:
    from sim.mission import load_waypoint_mission

    return load_waypoint_mission(name)


@lru_cache(maxsize=16)
def _gains(gains_file):
    """The gains a vehicle file names, read once (a campaign checks thousands of flights before flying)."""
    from sim.control.gains import load_gains

    return load_gains(gains_file)


@lru_cache(maxsize=16)
def nominal_config(vehicle: str) -> SimConfig:
    """The model the diagnosis compares a flight with: the vehicle file as it is (no effects, no overrides)."""
    from sim.diagnosis.pipeline import load_vehicle_config

    return load_vehicle_config(vehicle or None)


def effect_values(name: str, size: float, sim: SimConfig) -> tuple[dict, float | None]:
    """An effect at `size` times its proof case's distance from nominal (sim/effects/ `ProofCase`).

    Returns (values for the effect's config patch, the proof case's battery at take-off or None).
    """
    eff = REGISTRY[name]
    nominal = {p.name: p.nominal for p in eff.params(sim)}
    proof = eff.proof
    values = {k: n + size * (proof.values.get(k, n) - n) for k, n in nominal.items()}
    return {**values, **proof.extras}, proof.battery_start_v


def _nested(path: str, value) -> dict:
    out = value
    for part in reversed(path.split(".")):
        out = {part: out}
    return out


def _patched(model, patch: dict, group: str, prefix: str):
    """apply_overrides, its error said as the campaign's parameter: "group 'g': field 'sim.sensors...': ..."."""
    try:
        return apply_overrides(model, patch, "@")
    except ConfigError as e:
        first = str(e).splitlines()[0]
        raise ConfigError(first.replace("@: field '", f"group '{group}': field '{prefix}.", 1)) from None


def hidden_effects(inputs: dict, sim: SimConfig) -> tuple[dict, float | None]:
    """({effect: {param: value}} the inputs switch on, the battery at take-off they imply, V, or None)."""
    group = inputs.get("group", "?")
    effects: dict[str, dict] = {}
    battery = inputs.get("battery_start_v")
    for path, v in inputs.items():
        head, _, rest = path.partition(".")
        if head == "effect_size" and v != 0:
            values, proof_battery = effect_values(rest, v, sim)
            effects[rest] = {**effects.get(rest, {}), **values}
            if battery is None:
                battery = proof_battery
        elif head == "effects":
            name, param = rest.split(".")
            known = {p.name: p.nominal for p in REGISTRY[name].params(sim)}
            if param not in known and param not in REGISTRY[name].proof.extras:
                raise ConfigError(f"group '{group}': {path}: effect {name} has no parameter '{param}' on this "
                                  f"vehicle; it has {', '.join(known)}")
            effects[name] = {**known, **effects.get(name, {}), param: v}
    return effects, battery


def flight_spec(inputs: dict, record: bool = False) -> FlightSpec:
    """The flight the inputs describe (record: keep its full-rate recording); ConfigError names the parameter."""
    from sim.diagnosis.canonical import config_patch

    group = inputs.get("group", "?")
    sim = _base(inputs["vehicle"])
    mission = _mission(inputs["mission"])
    if "duration_s" in inputs:
        d = inputs["duration_s"]
        if not 0 < d <= 3600:
            raise ConfigError(f"group '{group}': duration_s: {d} must be in (0, 3600] s")
        mission = mission.model_copy(update={"duration_s": float(d)})
    effects, battery = hidden_effects(inputs, sim)
    sim_patch: dict = config_patch(effects, sim)
    gains_patch: dict = {}
    for path, v in inputs.items():
        head, _, rest = path.partition(".")
        if head == "sim":
            sim_patch = merge_patch(sim_patch, _nested(rest, v))
        elif head == "gains":
            gains_patch = merge_patch(gains_patch, _nested(rest, v))
    sim = _patched(sim, sim_patch, group, "sim")
    _patched(_gains(sim.vehicle.gains_file), gains_patch, group, "gains")   # checked here, applied by the lockstep batch
    soc = 1.0
    if battery is not None:
        b = sim.battery
        if not b.v_empty_v < battery <= b.v_full_v:
            raise ConfigError(f"group '{group}': battery_start_v: {battery} V outside the pack's "
                              f"({b.v_empty_v:g}, {b.v_full_v:g}] V")
        soc = (battery - b.v_empty_v) / (b.v_full_v - b.v_empty_v)     # the pack's voltage is linear in energy
    return FlightSpec(mission=mission, sim=sim, gains_overrides=gains_patch, seed=int(inputs["seed"]),
                      battery_soc=soc, record_every=FULL_RATE if record else 0)


def _one_line(e: BaseException) -> str:
    text = str(e).splitlines()[0] if str(e) else ""
    return f"{type(e).__name__}: {text}"


FINDING_KEYS = ("effect", "parameters", "uncertainty", "indistinguishable_from", "held_out_z", "summary")


def diagnosis_columns(result: dict) -> dict:
    """The table's view of a diagnosis: verdict, the effects named, their parameters, what is left."""
    findings = result.get("findings") or []
    return {"diag_verdict": result.get("verdict"),
            "diag_findings": [f["effect"] for f in findings],
            "diag_findings_json": json.dumps([{k: f.get(k) for k in FINDING_KEYS} for f in findings]),
            "diag_outside_vocabulary": [x["effect"] for x in result.get("outside_vocabulary") or []],
            "diag_unexplained_mismatches": len(result.get("unexplained_mismatches") or []),
            "diag_untestable": sorted((result.get("selection") or {}).get("untestable") or {})}


def metric_columns(m: dict) -> dict:
    """fly_specs's metrics as table columns: the inputs keep their names, the airframe is `airframe`."""
    out = {k: v for k, v in m.items() if k not in ("mission", "seed", "vehicle", "recording", "duration_s")}
    out["airframe"] = m.get("vehicle")
    return out


def run_flights(flights: list[dict], action: str) -> list[dict]:
    """Worker task: fly the flights as one lockstep batch (and diagnose each); one row per flight, in order."""
    diagnose_them = action == "fly_and_diagnose"
    rows = [dict(f) for f in flights]
    specs, flying = [], []
    for row in rows:
        try:
            spec = flight_spec(row, record=diagnose_them)
            effects, _ = hidden_effects(row, _base(row["vehicle"]))
        except Exception as e:  # noqa: BLE001 - one flight's failure is its row, not the batch's end
            row["error"] = _one_line(e)
            continue
        row["true_effects_json"] = json.dumps(effects, sort_keys=True)
        specs.append(spec)
        flying.append(row)
    if not specs:
        return rows
    t0 = time.perf_counter()
    try:
        results = fly_specs(specs)
    except Exception as e:  # noqa: BLE001
        for row in flying:
            row["error"] = _one_line(e)
        return rows
    wall = (time.perf_counter() - t0) / len(specs)
    for row, m in zip(flying, results):
        row["fly_wall_s"] = wall                # the lockstep batch's time shared out
        row.update(metric_columns(m))
        row.setdefault("duration_s", m["duration_s"])
        if diagnose_them:
            from sim.diagnosis import diagnose

            t0 = time.perf_counter()
            try:
                row.update(diagnosis_columns(diagnose(m["recording"].without_truth(),
                                                      nominal_config(row["vehicle"]))))
            except Exception as e:  # noqa: BLE001 - e.g. a flight too short to fit: said in the row
                row["diag_error"] = _one_line(e)
            row["diag_wall_s"] = time.perf_counter() - t0
    return rows
