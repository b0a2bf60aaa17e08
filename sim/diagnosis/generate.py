"""The proof set: closed-loop flights with a hidden effect the closed loop conceals (diagnosis.md "Proof").

Every case flies the same routine mission (`configs/diagnosis/generator.yaml`)
in the project's simulator, with one effect (or a pair) switched on at a
realistic size through the canonical config (`canonical.apply_effects`), the
sensors' default noise, and the same seed as its clean twin.  The twin shows the
effect is concealed: the position tracking (true position against the command)
is no worse than the clean flight's.  Clean flights with several seeds, and
robustness variants (another controller, noisier sensors, motion-capture
dropouts, rows missing from the log), complete the set.

`generate_cases(seed)` returns them in memory (Recording objects, for tests);
`write_proof_set(out, seed)` writes one CSV per case (without the `true_`
columns) and `manifest.json` with the true effects and the tracking errors.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field

from sim import layout as L
from sim.mission import FLY_THROTTLE
from sim.config import SimConfig, _Strict, load, load_sim_config
from sim.control.gains import GainsConfig, gains_for
from sim.diagnosis.canonical import apply_effects
from sim.diagnosis.settings import DIAGNOSIS_DIR
from sim.effects import REGISTRY
from sim.flight import Flight
from sim.guidance.waypoints import LAND_MISSION_END
from sim.mission import WaypointMission, mission_configs
from sim.config import apply_overrides
from sim.recording import Recording, simulated_meta, write_recording

TRACKING_STATES = (2, 3, 4)  # go to waypoint, hover at waypoint, continuous hover
RETRIES = 5                # a flight a failsafe cut short (e.g. a long tracker loss) is flown again ...
RETRY_SEED_STEP = 100      # ... with the seed advanced by this


class CaseSpec(_Strict):
    name: str
    effects: dict[str, dict[str, float]] = Field(default_factory=dict)
    tolerance: dict[str, float] = Field(default_factory=dict)
    battery_start_v: float | None = None


class RobustnessSpec(_Strict):
    name: str
    case: str                                   # a case name, or "clean"
    gains: dict[str, Any] = Field(default_factory=dict)
    sensors: dict[str, Any] = Field(default_factory=dict)
    gaps_s: list[list[float]] = Field(default_factory=list)


def registry_cases() -> list[CaseSpec]:
    """One case per registry effect: its proof case (sim/effects/), in registry order."""
    return [CaseSpec(name=e.name, effects={e.name: {**e.proof.values, **e.proof.extras}},
                     tolerance=e.proof.tolerance, battery_start_v=e.proof.battery_start_v)
            for e in REGISTRY.values()]


class OpenWorldSpec(_Strict):
    """A flight with something the effect vocabulary has no word for."""

    name: str
    description: str
    torque_scale: dict[int, float] = Field(default_factory=dict, description="rotor (1-based) -> reaction torque factor")
    rotor_fault: dict[str, float] | None = Field(None, description="intermittent fault: rotor, gain, every_s, length_s")
    stale_imu_fraction: float = Field(0.0, ge=0, lt=1, description="share of rows whose IMU values repeat the last")
    aero: dict[str, Any] = Field(default_factory=dict, description="environment.aero: flap damping, hub drag")
    sensors: dict[str, Any] = Field(default_factory=dict, description="sensor overrides (e.g. the IMU's low-pass)")
    effects: dict[str, dict[str, float]] = Field(default_factory=dict, description="vocabulary effects beside it")
    truth: dict[str, Any] = Field(default_factory=dict, description="what the discovery should name (the tests)")


class CleanVariety(_Strict):
    """Clean flights of other missions, seeds and noise levels: the discovery stage must name nothing."""

    missions: list[str] = Field(min_length=1, description="waypoint missions (configs/missions); 'proof': the generator's")
    noise_factors: list[float] = Field(min_length=1, description="IMU and motion-capture noise times these")
    count: int = Field(ge=1)


class GeneratorConfig(_Strict):
    mission: WaypointMission
    clean_seeds: list[int]
    concealment_factor: float = Field(ge=1)
    concealment_margin_m: float = Field(ge=0)
    cases: list[CaseSpec] = Field(default_factory=registry_cases, description="default: every registry effect's")
    pairs: list[CaseSpec]
    robustness: list[RobustnessSpec]
    open_world: list[OpenWorldSpec] = Field(default_factory=list)
    clean_variety: CleanVariety | None = None


@lru_cache(maxsize=2)
def _load(path: str) -> GeneratorConfig:
    return load(GeneratorConfig, path)


def load_generator_config(path: str | Path | None = None) -> GeneratorConfig:
    return _load(str(Path(path) if path else DIAGNOSIS_DIR / "generator.yaml"))


@dataclass
class GeneratedCase:
    name: str
    kind: str                          # single | pair | clean | robustness
    effects: dict[str, dict[str, float]]
    tolerance: dict[str, float]
    seed: int
    recording: Recording               # with true_ columns (tests of the simulator may read them)
    tracking_error_m: float
    clean_tracking_error_m: float | None = None
    variant: dict = field(default_factory=dict)

    def manifest_entry(self, file: str | None) -> dict:
        return {"name": self.name, "kind": self.kind, "file": file, "seed": self.seed,
                "effects": {e: {k: v for k, v in p.items() if k != "gust_std_n"} for e, p in self.effects.items()},
                "extras": {e: {"gust_std_n": p["gust_std_n"]} for e, p in self.effects.items() if "gust_std_n" in p},
                "tolerance": self.tolerance, "variant": self.variant,
                "tracking_error_m": self.tracking_error_m, "clean_tracking_error_m": self.clean_tracking_error_m}


# ------------------------------------------------------------------------------------------ flying
def fly(mission: WaypointMission, sim: SimConfig, gains: GainsConfig, seed: int,
        battery_start_v: float | None = None, rotor_fault: dict | None = None) -> Recording:
    """Fly the mission closed loop (as sim.scenario.fly_mission), optionally on a part-used battery.

    rotor_fault {rotor (1-based), gain, every_s, length_s}: an intermittent fault outside the effect vocabulary,
    the rotor's thrust and torque multiplied by `gain` for length_s at the start of every every_s.
    """
    sim, gains = mission_configs(mission, sim, gains)
    flight = Flight(sim, gains, mission.waypoint_list(), seed=seed, land_at_end=mission.land_at_end,
                    start_position=tuple(mission.start_position_m))
    if battery_start_v is not None:
        b = sim.battery
        frac = (b.v_full_v - battery_start_v) / (b.v_full_v - b.v_empty_v)
        flight.x[L.E] = float(np.clip(frac, 0.0, 1.0)) * b.energy_j
    rows = []
    t_up = min(mission.throttle_up_s, mission.duration_s)
    for length, throttle in ((t_up, 0.0), (mission.duration_s - t_up, FLY_THROTTLE)):
        if length > 1e-9:
            flight.set_input("throttle", throttle)
            rows.append(flight.run(length) if rotor_fault is None else _run_with_fault(flight, length, rotor_fault))
    meta = simulated_meta(mission.name, sim, gains, seed=seed)
    return Recording.from_array(flight.columns, np.vstack(rows), meta)


def _run_with_fault(flight: Flight, length: float, fault: dict) -> np.ndarray:
    """flight.run(length) with the rotor's gain switched between 1 and fault['gain'] on its schedule."""
    k = L.ROT_GAIN + int(fault["rotor"]) - 1
    nominal = float(flight.p[k])
    out, end = [], flight.t + length
    while flight.t < end - 1e-9:
        phase = flight.t % fault["every_s"]
        faulty = phase < fault["length_s"]
        until = fault["length_s"] - phase if faulty else fault["every_s"] - phase
        flight.p[k] = nominal * (fault["gain"] if faulty else 1.0)
        out.append(flight.run(max(min(until, end - flight.t), flight.dt)))
    flight.p[k] = nominal
    return np.vstack(out)


def open_world_cases(seed: int = 0, names=None) -> list[GeneratedCase]:
    """Flights with physics or faults outside the vocabulary (configs/diagnosis/generator.yaml `open_world`).

    The diagnosis must not call them clean and must not explain them by an implausible effect.
    """
    gc = load_generator_config()
    base = load_sim_config()
    gains = gains_for(base.vehicle)
    out = []
    for k, spec in enumerate(gc.open_world):
        if names is not None and spec.name not in names:
            continue
        sim = apply_effects(base, spec.effects, f"case {spec.name}") if spec.effects else base
        if spec.aero:
            sim = apply_overrides(sim, {"environment": {"aero": spec.aero}}, f"case {spec.name} aero")
        if spec.sensors:
            sim = apply_overrides(sim, {"sensors": spec.sensors}, f"case {spec.name} sensors")
        if spec.torque_scale:
            rotors = [r.model_dump() for r in sim.vehicle.rotors]
            for i, f in spec.torque_scale.items():
                rotors[int(i) - 1]["torque_nm"] = [f * c for c in rotors[int(i) - 1]["torque_nm"]]
            sim = apply_overrides(sim, {"vehicle": {"rotors": rotors}}, f"case {spec.name}")
        s = seed * 1000 + 500 + k
        rec = fly(gc.mission, sim, gains, s, rotor_fault=spec.rotor_fault)
        if spec.stale_imu_fraction:
            from sim.diagnosis.timing import hold_imu_rows
            rec = hold_imu_rows(rec, spec.stale_imu_fraction, np.random.default_rng(s))
        out.append(GeneratedCase(spec.name, "open_world", dict(spec.effects), {}, s, rec, tracking_error(rec), None,
                                 {"name": spec.name, "description": spec.description, "truth": spec.truth}))
    return out


def clean_variety_cases(seed: int = 0, count: int | None = None) -> list[GeneratedCase]:
    """`clean_variety` of generator.yaml: flight k flies mission k mod M with noise factor k mod F, seed 7000 + k."""
    from sim.mission import load_waypoint_mission

    gc = load_generator_config()
    cv = gc.clean_variety
    base = load_sim_config()
    gains = gains_for(base.vehicle)
    imu, mc = base.sensors.imu, base.sensors.mocap
    out = []
    for k in range(count or cv.count):
        name = cv.missions[k % len(cv.missions)]
        mission = gc.mission if name == "proof" else load_waypoint_mission(name)
        f = cv.noise_factors[(k // len(cv.missions)) % len(cv.noise_factors)]
        sim = apply_overrides(base, {"sensors": {
            "imu": {"accel_noise_std_m_s2": f * imu.accel_noise_std_m_s2, "gyro_noise_std_rad_s": f * imu.gyro_noise_std_rad_s},
            "mocap": {"position_noise_std_m": f * mc.position_noise_std_m,
                      "attitude_noise_std_rad": f * mc.attitude_noise_std_rad}}}, f"clean variety {k}")
        s = seed * 1000 + 7000 + k
        rec = fly(mission, sim, gains, s)
        out.append(GeneratedCase(f"clean_{name}_x{f:g}_{s}", "clean", {}, {}, s, rec, tracking_error(rec), None,
                                 {"mission": name, "noise_factor": f}))
    return out


def completed(rec: Recording, mission: WaypointMission) -> bool:
    """The flight flew the mission: it left the floor and no failsafe (tracker loss, link) landed it early."""
    reasons = set(np.unique(rec["land_reason"]).astype(int)) - {0}
    ok = {LAND_MISSION_END} if mission.land_at_end else set()
    return bool(np.nanmax(rec["true_z"]) > 0.1) and reasons <= ok


def tracking_error(rec: Recording) -> float:
    """RMS distance of the true position from the (sigmoid-shaped) command while tracking waypoints, m."""
    sel = np.isin(rec["fsm_state"], TRACKING_STATES)
    d = np.sqrt((rec["true_x"] - rec["cmd_x"]) ** 2 + (rec["true_y"] - rec["cmd_y"]) ** 2
                + (rec["true_z"] - rec["cmd_z_sigmoid"]) ** 2)[sel]
    return float(np.sqrt(np.mean(d * d))) if len(d) else float("nan")


def cut_gaps(rec: Recording, gaps_s: list[list[float]]) -> Recording:
    """The recording with the rows inside each [t0, t1) removed (a log with holes)."""
    keep = np.ones(len(rec), bool)
    for t0, t1 in gaps_s:
        keep &= ~((rec["t"] >= t0) & (rec["t"] < t1))
    return rec.slice(keep)


# ------------------------------------------------------------------------------------------ the set
def _flight_cfgs(base: SimConfig, gains: GainsConfig, effects: dict, sensors: dict, gains_patch: dict, name: str):
    sim = apply_effects(base, effects, f"case {name}") if effects else base
    if sensors:
        sim = apply_overrides(sim, {"sensors": sensors}, f"case {name} sensors")
    g = apply_overrides(gains, gains_patch, f"case {name} gains") if gains_patch else gains
    return sim, g


def generate_cases(seed: int = 0, include=("single", "pair", "clean", "robustness"), names=None,
                   config: GeneratorConfig | None = None) -> list[GeneratedCase]:
    """Fly the proof set in memory; `names` restricts it to some case names."""
    gc = config or load_generator_config()
    base = load_sim_config()
    gains = gains_for(base.vehicle)
    out: list[GeneratedCase] = []
    specs = {c.name: c for c in gc.cases}

    def want(n):
        return names is None or n in names

    def one(spec: CaseSpec, kind: str, s: int, sensors=None, gains_patch=None, gaps=None, variant=None):
        sim, g = _flight_cfgs(base, gains, spec.effects, sensors or {}, gains_patch or {}, spec.name)
        for _ in range(RETRIES):
            rec = fly(gc.mission, sim, g, s, spec.battery_start_v)
            if completed(rec, gc.mission):
                break
            s += RETRY_SEED_STEP
        twin_sim, twin_g = _flight_cfgs(base, gains, {}, sensors or {}, gains_patch or {}, spec.name)
        twin = fly(gc.mission, twin_sim, twin_g, s, spec.battery_start_v) if spec.effects else rec
        te, tw = tracking_error(rec), tracking_error(twin)
        if gaps:
            rec = cut_gaps(rec, gaps)
        return GeneratedCase(spec.name if kind != "robustness" else variant["name"], kind, spec.effects,
                             spec.tolerance, s, rec, te, tw, variant or {})

    k = 0
    if "single" in include:
        for spec in gc.cases:
            k += 1
            if want(spec.name):
                out.append(one(spec, "single", seed * 1000 + k))
    if "pair" in include:
        for spec in gc.pairs:
            k += 1
            if want(spec.name):
                out.append(one(spec, "pair", seed * 1000 + k))
    if "clean" in include:
        for s in gc.clean_seeds:
            if want(f"clean_{s}"):
                c = one(CaseSpec(name=f"clean_{s}"), "clean", seed * 1000 + s)
                out.append(c)
    if "robustness" in include:
        for r in gc.robustness:
            k += 1
            if not want(r.name):
                continue
            spec = specs[r.case] if r.case != "clean" else CaseSpec(name="clean")
            variant = {"name": r.name, "case": r.case, "gains": r.gains, "sensors": r.sensors, "gaps_s": r.gaps_s}
            out.append(one(spec, "robustness", seed * 1000 + k, r.sensors, r.gains, r.gaps_s, variant))
    return out


def case_names(config: GeneratorConfig | None = None) -> list[str]:
    gc = config or load_generator_config()
    return ([c.name for c in gc.cases] + [c.name for c in gc.pairs] + [f"clean_{s}" for s in gc.clean_seeds]
            + [r.name for r in gc.robustness])


def write_proof_set(out: str | Path, seed: int = 0, progress=None, names=None) -> dict:
    """Write one CSV per case (no `true_` columns) and manifest.json; return the manifest (`names`: a subset)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cases = generate_cases(seed, names=names)
    entries = []
    for i, c in enumerate(cases):
        if progress:
            progress(i / len(cases), f"writing {c.name}")
        f = f"{c.name}.csv"
        write_recording(out / f, c.recording.without_truth())
        entries.append(c.manifest_entry(f))
    gc = load_generator_config()
    manifest = {"generator": "sim.diagnosis.generate", "seed": seed, "mission": gc.mission.name,
                "concealment": {"factor": gc.concealment_factor, "margin_m": gc.concealment_margin_m,
                                "metric": "RMS of true position minus command while tracking, m"},
                "cases": entries}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2))
    if progress:
        progress(1.0, "done")
    return manifest
