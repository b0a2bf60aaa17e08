"""What a worker does with a campaign's flights: build each one's configs from its inputs, fly, diagnose.

`flight_spec(inputs)` is the one place that turns a flight's inputs (spec.py) into what flies: the mission
(its length set), the simulator config with the effects and overrides applied, the gains, the seed and
the battery at take-off.  The driver calls it once per flight before anything flies, so a bad value is
refused up front with the field named; the workers call it again to fly.

Results are flat rows (one per flight): the inputs, the flight's metrics (sim/scenario.py
`mission_metrics`, the generator's tracking error), and for `fly_and_diagnose` the diagnosis' verdict and
findings (sim/diagnosis/pipeline.py against the vehicle file's nominal model).  A flight that fails
becomes a row with `error`, never a lost batch.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from functools import lru_cache

from sim.config import ConfigError, SimConfig, apply_overrides, merge_patch
from sim.control.gains import GainsConfig
from sim.effects import REGISTRY
from sim.mission import WaypointMission

from backend.campaign.spec import TEXT_PATHS


@dataclass(frozen=True)
class FlightSpec:
    """One closed-loop flight: the mission (its duration_s the flight's length), configs, seed, battery."""

    mission: WaypointMission
    sim: SimConfig
    gains: GainsConfig
    seed: int
    battery_start_v: float | None = None
    hidden_effects: dict | None = None      # {effect: {param: value}} switched on in `sim` (for the table)


@lru_cache(maxsize=16)
def _base(vehicle: str) -> tuple[SimConfig, GainsConfig]:
    from sim.config import load_sim_config
    from sim.control.gains import gains_for

    sim = load_sim_config(vehicle=vehicle or None)
    return sim, gains_for(sim.vehicle)


@lru_cache(maxsize=16)
def _mission(name: str) -> WaypointMission:
    from sim.mission import load_waypoint_mission

    return load_waypoint_mission(name)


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


def flight_spec(inputs: dict) -> FlightSpec:
    """The flight the inputs describe; ConfigError names the parameter and the reason."""
    group = inputs.get("group", "?")
    sim, gains = _base(inputs["vehicle"])
    mission = _mission(inputs["mission"])
    if "duration_s" in inputs:
        d = inputs["duration_s"]
        if not 0 < d <= 3600:
            raise ConfigError(f"group '{group}': duration_s: {d} must be in (0, 3600] s")
        mission = mission.model_copy(update={"duration_s": float(d)})
    effects: dict[str, dict] = {}
    battery = inputs.get("battery_start_v")
    sim_patch: dict = {}
    gains_patch: dict = {}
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
        elif head == "sim":
            sim_patch = merge_patch(sim_patch, _nested(rest, v))
        elif head == "gains":
            gains_patch = merge_patch(gains_patch, _nested(rest, v))
    if effects:
        from sim.diagnosis.canonical import config_patch

        sim = _patched(sim, config_patch(effects, sim), group, "sim")
    sim = _patched(sim, sim_patch, group, "sim")
    gains = _patched(gains, gains_patch, group, "gains")
    if battery is not None and not sim.battery.v_empty_v <= battery <= sim.battery.v_full_v:
        raise ConfigError(f"group '{group}': battery_start_v: {battery} V outside the pack's "
                          f"{sim.battery.v_empty_v:g}..{sim.battery.v_full_v:g} V")
    return FlightSpec(mission, sim, gains, int(inputs["seed"]), battery, effects)


def fly(spec: FlightSpec):
    """The flight's recording (with true_ columns), flown closed loop on the single-vehicle path."""
    from sim.diagnosis.generate import fly as fly_closed_loop

    return fly_closed_loop(spec.mission, spec.sim, spec.gains, spec.seed, spec.battery_start_v)


def flight_metrics(spec: FlightSpec, rec) -> dict:
    """Scalar metrics of one flight (SI units, names as in metrics.json)."""
    import numpy as np

    from sim.diagnosis.generate import completed, tracking_error
    from sim.scenario import mission_metrics

    m = mission_metrics(spec.mission, rec)
    out = {k: m.get(k) for k in ("duration_s", "all_steps_settled", "max_cross_track_error_m",
                                 "rms_cross_track_error_m", "final_fsm_state")}
    out["tracking_error_m"] = tracking_error(rec)
    out["completed"] = completed(rec, spec.mission)
    out["max_tilt_deg"] = float(np.degrees(np.nanmax(np.hypot(rec["true_roll"], rec["true_pitch"]))))
    out["final_battery_v"] = float(rec["true_battery_v"][-1])
    return out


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


def run_flights(flights: list[dict], action: str) -> list[dict]:
    """Worker task: fly (and diagnose) each flight; one row per flight, in order."""
    rows = []
    for inputs in flights:
        row = dict(inputs)
        try:
            spec = flight_spec(inputs)
            t0 = time.perf_counter()
            rec = fly(spec)
            row["fly_wall_s"] = time.perf_counter() - t0
            row.update(flight_metrics(spec, rec))
            row["true_effects_json"] = json.dumps(spec.hidden_effects or {}, sort_keys=True)
        except Exception as e:  # noqa: BLE001 - one flight's failure is its row, not the batch's end
            row["error"] = _one_line(e)
            rows.append(row)
            continue
        if action == "fly_and_diagnose":
            from sim.diagnosis import diagnose

            t0 = time.perf_counter()
            try:
                row.update(diagnosis_columns(diagnose(rec.without_truth(), nominal_config(inputs["vehicle"]))))
            except Exception as e:  # noqa: BLE001 - e.g. a flight too short to fit: said in the row
                row["diag_error"] = _one_line(e)
            row["diag_wall_s"] = time.perf_counter() - t0
        rows.append(row)
    return rows


def input_keys(inputs: dict) -> list[str]:
    """Which of a flight's keys are parameters (not bookkeeping): for figures and summaries."""
    return [k for k in inputs if k not in ("flight_id", "group") and k not in TEXT_PATHS]
