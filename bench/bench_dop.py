"""Benchmark: FOV-limited pseudorange DOP on a 200 x 200 grid at one height, ten ASEIL cameras.

    .venv/bin/python bench/bench_dop.py [--runs 21] [--baseline-grid 20]

Prints the median time of the vectorised code (target: at most 20 ms) and, measured
in the same run, a naive baseline -- a Python loop over points that builds H
for the visible cameras and inverts H^T H with numpy.linalg.inv -- timed on a
smaller grid and scaled linearly to 200 x 200 points, and the ratio.  The two
are checked to agree on the small grid.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sim.dop.cameras import CameraArray  # noqa: E402
from sim.dop.config import load_camera_file  # noqa: E402
from sim.dop.dop import pseudorange_dop  # noqa: E402
from sim.dop.maps import grid_points  # noqa: E402

GRID = 200
HEIGHT_M = 1.2


def naive_pdop(points: np.ndarray, cams: CameraArray) -> np.ndarray:
    """Per-point loop: the straightforward transcription of eq. 39-45 with the FOV test."""
    out = np.full(len(points), np.nan)
    for j, p in enumerate(points):
        rows = []
        for c, r, th, tv in zip(cams.positions, cams.rotations, cams.tan_half_h, cams.tan_half_v):
            d = p - c
            q = r.T @ d
            if q[2] > 0 and abs(q[0]) <= th * q[2] and abs(q[1]) <= tv * q[2]:
                rows.append(d / np.linalg.norm(d))
        if len(rows) >= 3:
            h = np.array(rows)
            ata = h.T @ h
            if np.linalg.cond(ata) < 1e9:
                out[j] = np.sqrt(np.trace(np.linalg.inv(ata)))
    return out


def timed(fn, runs: int) -> float:
    ts = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=21)
    ap.add_argument("--baseline-grid", type=int, default=20)
    ap.add_argument("--baseline-runs", type=int, default=3)
    a = ap.parse_args(argv)
    cfg = load_camera_file()
    cams = CameraArray.from_config(cfg)
    big = grid_points(np.linspace(*cfg.room.x_m, GRID), np.linspace(*cfg.room.y_m, GRID), HEIGHT_M)
    small = grid_points(np.linspace(*cfg.room.x_m, a.baseline_grid), np.linspace(*cfg.room.y_m, a.baseline_grid), HEIGHT_M)

    pseudorange_dop(big, cams)  # warm-up
    t_vec = timed(lambda: pseudorange_dop(big, cams), a.runs)
    t_naive_small = timed(lambda: naive_pdop(small, cams), a.baseline_runs)
    t_naive = t_naive_small * len(big) / len(small)

    ref, vec = naive_pdop(small, cams), pseudorange_dop(small, cams).pdop
    agree = np.array_equal(np.isnan(ref), np.isnan(vec)) and np.allclose(ref[~np.isnan(ref)], vec[~np.isnan(vec)], rtol=1e-9)

    print(f"case: {GRID}x{GRID} grid at z = {HEIGHT_M} m, {len(cams)} cameras, FOV limited, pseudorange DOP")
    print(f"vectorised: {t_vec * 1e3:.2f} ms (median of {a.runs})  target <= 20 ms: {'OK' if t_vec <= 0.020 else 'MISSED'}")
    print(f"naive loop: {t_naive_small * 1e3:.1f} ms on {a.baseline_grid}x{a.baseline_grid} (median of {a.baseline_runs}),"
          f" scaled to {GRID}x{GRID}: {t_naive * 1e3:.0f} ms")
    print(f"speed-up: {t_naive / t_vec:.0f}x   results agree on the small grid: {agree}")
    return 0 if agree else 1


if __name__ == "__main__":
    sys.exit(main())
