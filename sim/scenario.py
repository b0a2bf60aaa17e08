"""Fly a waypoint mission in the simulator and write its recording, metrics and figures.

What `qball sim SCENARIO` runs.  The recording is streamed to disk while the
simulation runs (one chunk per simulated second).
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.analysis.step_metrics import all_steps, cross_track_error, height_mapping_factors
from sim.config import SimConfig, load_sim_config
from sim.control.gains import GainsConfig, gains_for, gains_header
from sim.figures import flight_figures, ground_track
from sim.flight import Flight
from sim.mission import WaypointMission, mission_configs
from sim.config import apply_overrides
from sim.recording import Recording, RecordingWriter, simulated_meta


@dataclass
class FlightResult:
    recording: Recording
    metrics: dict
    wall_s: float


def mission_flight(mission: WaypointMission, sim: SimConfig, gains: GainsConfig, seed: int = 0,
                   battery_soc: float = 1.0, fsm=None) -> Flight:
    """The unflown Flight of a mission (its configs already patched by `mission_configs`); fsm: the state
    machine's config (None: configs/guidance/waypoint_fsm.yaml, read again)."""
    return Flight(sim, gains, mission.waypoint_list(), seed=seed, land_at_end=mission.land_at_end,
                  start_position=tuple(mission.start_position_m), battery_soc=battery_soc, fsm=fsm)


def recording_meta(mission: WaypointMission, sim: SimConfig, gains: GainsConfig, seed: int) -> dict:
    return simulated_meta(mission.name, sim, gains, seed=seed, gains=gains_header(gains))


def fly_mission(mission: WaypointMission, sim: SimConfig | None = None, gains: GainsConfig | None = None,
                seed: int = 0, duration_s: float | None = None, out_csv: Path | None = None,
                progress=None, battery_soc: float = 1.0) -> FlightResult:
    """Fly the mission; optionally stream the recording to out_csv; return recording and metrics."""
    sim = sim or load_sim_config()
    sim, gains = mission_configs(mission, sim, gains or gains_for(sim.vehicle))
    flight = mission_flight(mission, sim, gains, seed, battery_soc)
    duration = duration_s if duration_s is not None else mission.duration_s
    meta = recording_meta(mission, sim, gains, seed)
    writer = RecordingWriter(out_csv, flight.columns, meta) if out_csv else None
    chunks = []
    t0 = time.perf_counter()
    dt = flight.dt
    chunk = int(round(1.0 / dt))         # one simulated second per chunk
    phases = mission.throttle_phases(duration, dt)
    total = sum(n for n, _ in phases)
    try:
        done = 0
        for ticks, throttle in phases:
            flight.set_input("throttle", throttle)
            while ticks > 0:
                n = min(chunk, ticks)
                rows = flight.run(n * dt)
                chunks.append(rows)
                if writer:
                    writer.write_rows(rows)
                ticks -= n
                done += n
                if progress:
                    progress(duration * done / total, duration)
    finally:
        if writer:
            writer.close()
    wall = time.perf_counter() - t0
    rec = Recording.from_array(flight.columns, np.vstack(chunks), meta)
    return FlightResult(rec, mission_metrics(mission, rec), wall)


def mission_metrics(mission: WaypointMission, rec: Recording) -> dict:
    steps = all_steps(rec)
    m: dict = {"mission": mission.name, "duration_s": float(rec["t"][-1] - rec["t"][0]), "steps": steps,
               "all_steps_settled": all(s["settled"] for s in steps)}
    path = mission.ground_path()
    if path is not None:
        # from reaching the first waypoint onwards: the path the operator commanded
        reached = np.flatnonzero(rec["fsm_state"] >= 3)
        t_from = float(rec["t"][reached[0]]) if reached.size else float(rec["t"][0])
        ct = cross_track_error(rec, path, t_from)
        m["max_cross_track_error_m"] = float(ct.max()) if ct.size else None
        m["rms_cross_track_error_m"] = float(np.sqrt(np.mean(ct ** 2))) if ct.size else None
    if "mocap_z" in rec and len(set(w.height_m for w in mission.waypoints)) > 1:
        m["height_mapping"] = height_mapping_factors(rec)
    m["final_fsm_state"] = int(rec["fsm_state"][-1])
    return m


def _progress_printer(label: str):
    last = [-1]

    def show(done, total):
        pct = int(100 * done / total) if total else 100
        if pct // 10 != last[0] // 10 or done >= total:
            print(f"\r{label}: {done:6.1f} / {total:.1f} s simulated ({pct:3d} %)", end="", file=sys.stderr)
            last[0] = pct
            if done >= total:
                print(file=sys.stderr)
    return show


def run_scenario(mission: WaypointMission, out: Path, seed: int = 0, sim: SimConfig | None = None,
                 gains: GainsConfig | None = None, duration_s: float | None = None, figures: bool = True) -> dict:
    """Fly, then write recording.csv, metrics.json and figures under out; return the metrics.

    A mission with a `sweep` flies once per value (sub-folders and one ground track each).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sim = sim or load_sim_config()
    gains = gains or gains_for(sim.vehicle)
    xy = [[w.x_m, w.y_m] for w in mission.waypoints]
    if mission.sweep:
        (key, values), = mission.sweep.items()
        runs = []
        for v in values:
            g = apply_overrides(gains, {"limits": {key: v}}, f"sweep {key}={v}")
            sub = out / f"{key}_{v:g}"
            res = fly_mission(mission, sim, g, seed, duration_s, sub / "recording.csv",
                              _progress_printer(f"{mission.name} {key}={v:g}"))
            if figures:
                ground_track(res.recording, out / f"ground_track_{key}_{v:g}.png", xy, f"Ground track, {key} = {v:g}")
            res.metrics[key] = v
            (sub / "metrics.json").write_text(json.dumps(res.metrics, indent=2))
            runs.append(res.metrics)
        # the sweep's own recording is its nominal run (Table 8 value) so the output contract holds
        nominal = min(values, key=lambda v: abs(v - getattr(gains.limits, key)))
        (out / "recording.csv").write_bytes((out / f"{key}_{nominal:g}" / "recording.csv").read_bytes())
        metrics = {"mission": mission.name, "sweep_field": key, "runs": runs,
                   "steps": next(r for r in runs if r[key] == nominal)["steps"],
                   "max_cross_track_error_m": next(r for r in runs if r[key] == nominal)["max_cross_track_error_m"]}
    else:
        res = fly_mission(mission, sim, gains, seed, duration_s, out / "recording.csv",
                          _progress_printer(mission.name))
        metrics = res.metrics
        metrics["wall_time_s"] = res.wall_s
        metrics["realtime_factor"] = metrics["duration_s"] / res.wall_s if res.wall_s > 0 else math.inf
        if figures:
            metrics["figures"] = [p.name for p in flight_figures(res.recording, out, xy)]
    metrics["seed"] = seed
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    return metrics
