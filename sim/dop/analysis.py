"""The analyses behind ``qball dop``: maps, trajectory DOP and placement, written as PNG, NPZ and JSON.

Each ``run_*`` returns the JSON-ready summary it writes.  Frame W (x North,
y West, z Up), metres; DOPs are dimensionless, bearing-model values are 1-sigma
errors in metres.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

import numpy as np
import yaml

from sim.dop import figures
from sim.dop.cameras import CameraArray, camera_entries
from sim.dop.config import CameraFileConfig, DopAnalysisConfig
from sim.dop.dop import MODELS
from sim.dop.exchange import clearances, exchange_paths
from sim.dop.maps import TrajectoryDop, room_map, summarize, trajectory_dop, zone_map
from sim.dop.placement import PlacementResult, evaluate_set, optimize, sample_points

UNITS = {
    "pseudorange": "dimensionless DOP (thesis model)",
    "pseudorange_clock": "dimensionless DOP (with a clock term; diagnostic)",
    "bearing": "m, 1-sigma position error (triangulation model)",
}


def min_cameras_for(model: str, an: DopAnalysisConfig) -> int:
    if model == "pseudorange":
        return an.min_cameras.pseudorange
    if model == "bearing":
        return an.min_cameras.bearing
    return MODELS[model][1]


def write_json(path: str | Path, data: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")
    return path


def _model_header(cfg_path, cams, model, ideal, an) -> dict:
    return {
        "cameras_file": str(cfg_path),
        "cameras": len(cams),
        "model": model,
        "units": UNITS[model],
        "ideal": bool(ideal),
        "fov": "ignored" if ideal else "limited",
        "min_cameras": min_cameras_for(model, an),
        "frame": "W: x North, y West, z Up, m",
    }


# --------------------------------------------------------------------------- maps
def run_maps(cfg: CameraFileConfig, cfg_path, cams: CameraArray, an: DopAnalysisConfig, heights: list[float],
             model: str = "pseudorange", ideal: bool = False, grid_points: int | None = None,
             out_dir: str | Path | None = None, make_figures: bool = True, title: str | None = None) -> dict:
    """Room maps and zone statistics per height; writes maps.npz, PNGs and summary.json into out_dir."""
    kw = dict(model=model, ideal=ideal, min_cameras=min_cameras_for(model, an), rcond=an.map.singular_rcond)
    n = grid_points or an.map.grid_points
    room_maps = [room_map(cams, cfg.room, n, z, **kw) for z in heights]
    per_height = {}
    for z, rm in zip(heights, room_maps):
        stats = summarize(zone_map(cams, cfg.flyable_zone, an.map.zone_spacing_m, z, **kw).result)
        room = summarize(rm.result)
        stats["room"] = {k: room[k] for k in ("tracked_fraction", "visible_cameras_mean", "pdop_median")}
        per_height[f"{z:g}"] = stats
    summary = {**_model_header(cfg_path, cams, model, ideal, an), "heights_m": list(heights),
               "zone": cfg.flyable_zone.model_dump(), "statistics_over": "flyable zone (room: whole floor plan)",
               "per_height": per_height, "files": {}}
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        arrays = {"x": room_maps[0].x, "y": room_maps[0].y, "heights_m": np.array(heights, dtype=float),
                  "camera_positions": cams.positions, "camera_rotations": cams.rotations}
        for k in ("gdop", "pdop", "hdop", "vdop", "count", "tracked"):
            arrays[k] = np.stack([getattr(m.result, k) for m in room_maps])
        np.savez_compressed(out / "maps.npz", **arrays)
        summary["files"]["maps"] = str(out / "maps.npz")
        if make_figures:
            name = title or f"{Path(str(cfg_path)).stem} ({len(cams)} cameras)"
            fov = "FOV ignored" if ideal else "FOV limited"
            levels = an.figures.sigma_levels_mm if model == "bearing" else an.figures.dop_levels
            for q in ("pdop", "hdop", "vdop"):
                p = figures.plot_dop_maps(room_maps, q, cams, cfg, levels, out / f"{q}_maps.png",
                                          f"{q.upper()} - {name} ({fov})", an.figures.dpi)
                summary["files"][f"{q}_maps"] = str(p)
            p = figures.plot_count_maps(room_maps, cams, cfg, out / "visible_cameras.png",
                                        f"Visible cameras - {name} ({fov})", min_cameras_for(model, an), an.figures.dpi)
            summary["files"]["visible_cameras"] = str(p)
        write_json(out / "summary.json", summary)
        summary["files"]["summary"] = str(out / "summary.json")
    return summary


# --------------------------------------------------------------------------- trajectories
def exchange_tracks(an: DopAnalysisConfig) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    p = exchange_paths(an.exchange)
    return {"Qball A": (p.t, p.a), "Qball B": (p.t, p.b)}


def run_trajectory(cfg: CameraFileConfig, cfg_path, cams: CameraArray, an: DopAnalysisConfig,
                   tracks: dict[str, tuple[np.ndarray, np.ndarray]], source: str, model: str = "pseudorange",
                   ideal: bool = False, out_dir: str | Path | None = None, make_figures: bool = True,
                   title: str | None = None) -> dict:
    """DOP along each named path (t, points (M,3)); writes trajectory.npz, PNGs and trajectory.json."""
    kw = dict(model=model, ideal=ideal, min_cameras=min_cameras_for(model, an), rcond=an.map.singular_rcond)
    results: dict[str, TrajectoryDop] = {name: trajectory_dop(p, cams, t, **kw) for name, (t, p) in tracks.items()}
    summary = {**_model_header(cfg_path, cams, model, ideal, an), "trajectory": source,
               "per_vehicle": {name: r.summary() for name, r in results.items()}, "files": {}}
    if source == "exchange":
        summary["exchange"] = {**an.exchange.model_dump(), **clearances(exchange_paths(an.exchange), an.exchange)}
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        arrays = {}
        for i, (name, r) in enumerate(results.items()):
            for k in ("pdop", "hdop", "vdop", "count", "tracked"):
                arrays[f"v{i}_{k}"] = getattr(r.result, k)
            arrays[f"v{i}_t"], arrays[f"v{i}_points"], arrays[f"v{i}_ratio"] = r.t, r.points, r.result.ratio
        arrays["names"] = np.array(list(results))
        np.savez_compressed(out / "trajectory.npz", **arrays)
        summary["files"]["trajectory"] = str(out / "trajectory.npz")
        if make_figures:
            name = title or f"{Path(str(cfg_path)).stem} ({len(cams)} cameras)"
            fov = "FOV ignored" if ideal else "FOV limited"
            p = figures.plot_trajectory_dop(results, out / "trajectory_dop.png", f"DOP along {source} - {name} ({fov})",
                                            an.figures.dpi)
            summary["files"]["trajectory_dop"] = str(p)
            obstacle = ((an.exchange.obstacle_centre_m, an.exchange.obstacle_radius_m) if source == "exchange" else None)
            p = figures.plot_paths({k: r.points for k, r in results.items()}, cams, cfg, out / "trajectory_path.png",
                                   f"Path: {source}", obstacle, an.figures.dpi)
            summary["files"]["trajectory_path"] = str(p)
        write_json(out / "trajectory.json", summary)
        summary["files"]["summary"] = str(out / "trajectory.json")
    return summary


# --------------------------------------------------------------------------- placement
def camera_file_dict(cfg: CameraFileConfig, cams: CameraArray, description: str) -> dict:
    """A complete camera file (loadable by ``--cameras``) for `cams` in the room of `cfg`."""
    return {
        "description": description,
        "frame": "W",
        "sensor": cfg.sensor.model_dump(mode="json"),
        "room": cfg.room.model_dump(mode="json"),
        "flyable_zone": cfg.flyable_zone.model_dump(mode="json"),
        "cameras": camera_entries(cams),
    }


def _per_height_objective(cams, cfg, s, heights) -> dict:
    out = {}
    for z in heights:
        sub = s.model_copy(update={"sample_heights_m": [z]})
        out[f"{z:g}"] = evaluate_set(cams, sample_points(cfg, sub), sub).as_dict(s.pdop_percentile)
    return out


def run_optimize(cfg: CameraFileConfig, cfg_path, reference: CameraArray, an: DopAnalysisConfig, budget: int,
                 keep_existing: bool = False, out_dir: str | Path | None = None, make_figures: bool = True,
                 progress: Callable[[str], None] | None = None) -> dict:
    """Run the placement optimizer; writes cameras_optimized.yaml (+ maps of before/after) into out_dir."""
    s = an.placement
    res: PlacementResult = optimize(cfg, s, budget, keep=reference if keep_existing else None,
                                    reference=reference, progress=progress, rcond=an.map.singular_rcond)
    pct = s.pdop_percentile
    desc = (f"Optimized placement: {budget} cameras ({'ASEIL ten kept + ' + str(budget - len(reference)) + ' added' if keep_existing else 'all placed'}),"
            f" seed {s.seed}; objective: tracked fraction, then PDOP p{pct:g}")
    cam_file = camera_file_dict(cfg, res.cameras, desc)
    summary = {
        "cameras_file": str(cfg_path),
        "budget": budget,
        "keep_existing": bool(keep_existing),
        "objective": {
            "primary": f"fraction of flyable-volume samples seen by >= {s.min_cameras} cameras (FOV limited, non-singular)",
            "secondary": f"PDOP percentile {pct:g} over tracked samples (100 = worst), lower is better",
            "sample_heights_m": s.sample_heights_m,
            "sample_spacing_m": s.sample_spacing_m,
            "samples": res.samples,
        },
        "before": res.before.as_dict(pct) if res.before else None,
        "after_greedy": res.after_greedy.as_dict(pct),
        "after": res.after.as_dict(pct),
        "before_per_height": _per_height_objective(reference, cfg, s, s.sample_heights_m),
        "after_per_height": _per_height_objective(res.cameras, cfg, s, s.sample_heights_m),
        "search": {
            "candidates": res.candidates,
            "greedy_evaluations": res.greedy_evaluations,
            "refine_evaluations": res.evaluations,
            "refine_sweeps": res.sweeps,
            "stopped_by": res.stopped_by,
            "seconds": round(res.seconds, 3),
            "seed": s.seed,
        },
        "surfaces": list(res.surfaces),
        "camera_set": cam_file,
        "files": {},
    }
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        yml = out / "cameras_optimized.yaml"
        header = ("# Written by `qball dop optimize`; loadable with `qball dop --cameras THIS_FILE`.\n"
                  "# Frame W: x North, y West, z Up, metres; orientation_deg: yaw from +x toward +y,\n"
                  "# pitch = elevation of the optical axis (negative looks down), roll about it.\n")
        yml.write_text(header + yaml.safe_dump(cam_file, sort_keys=False, default_flow_style=None, width=120))
        summary["files"]["cameras"] = str(yml)
        if make_figures:
            heights = s.sample_heights_m
            for tag, cams in (("before", reference), ("after", res.cameras)):
                r = run_maps(cfg, cfg_path, cams, an, heights, out_dir=out / tag, make_figures=True,
                             title=f"{tag}: {len(cams)} cameras")
                summary["files"][tag] = r["files"]
    return summary
