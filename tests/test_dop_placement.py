"""Placement optimizer (sim/dop/placement.py) on a coarse, fast version of the ASEIL problem."""
from __future__ import annotations

import numpy as np
import pytest

from sim.dop.cameras import CameraArray
from sim.dop.config import load_analysis, load_camera_file
from sim.dop.placement import (aim_points, candidate_mounts, evaluate_set, optimize, sample_points)


def coarse_settings():
    """The project's placement settings on a coarse grid (seconds, not tens of seconds)."""
    s = load_analysis().placement
    return s.model_copy(update={
        "sample_spacing_m": 0.5,
        "sample_heights_m": [0.5, 1.5, 2.5],
        "mounts": s.mounts.model_copy(update={"wall_spacing_m": 1.0, "ceiling_spacing_m": 2.0}),
        "aims": s.aims.model_copy(update={"grid": (2, 2)}),
        "refine": s.refine.model_copy(update={"max_sweeps": 4, "max_evaluations": 400}),
    })


@pytest.fixture(scope="module")
def aseil():
    cfg = load_camera_file()
    return cfg, CameraArray.from_config(cfg)


def test_candidates_respect_the_room_and_the_mount_limit(aseil):
    cfg, _ = aseil
    s = load_analysis().placement
    m = candidate_mounts(cfg, s)
    r = cfg.room
    assert (m.positions[:, 2] <= r.max_mount_height_m).all()
    assert (m.positions[:, 0] >= r.x_m[0]).all() and (m.positions[:, 0] <= r.x_m[1]).all()
    assert (m.positions[:, 1] >= r.y_m[0]).all() and (m.positions[:, 1] <= r.y_m[1]).all()
    assert set(m.surface.tolist()) == {0, 1, 2, 3, 4}
    a = aim_points(cfg, s)
    assert len(a) == s.aims.grid[0] * s.aims.grid[1] * len(s.aims.heights_m)
    p = sample_points(cfg, s)
    assert set(np.round(p[:, 2], 6)) == set(np.round(s.sample_heights_m, 6))


def test_optimizer_beats_the_aseil_set_with_the_same_budget_and_is_deterministic(aseil):
    cfg, ref = aseil
    s = coarse_settings()
    r1 = optimize(cfg, s, 10, reference=ref)
    assert r1.before.key() < r1.after.key()
    assert r1.after.tracked_fraction >= r1.before.tracked_fraction
    assert r1.after.key() >= r1.after_greedy.key()  # refinement never makes it worse
    assert len(r1.cameras) == 10
    assert len({tuple(p) for p in r1.cameras.positions}) == 10  # one camera per mount
    # the returned set re-evaluates to the reported objective
    again = evaluate_set(r1.cameras, sample_points(cfg, s), s)
    assert again.tracked == r1.after.tracked and again.pdop_pct == pytest.approx(r1.after.pdop_pct)
    r2 = optimize(cfg, s, 10, reference=ref)
    np.testing.assert_array_equal(r2.cameras.positions, r1.cameras.positions)
    np.testing.assert_array_equal(r2.cameras.rotations, r1.cameras.rotations)


def test_keep_existing_adds_cameras_without_moving_the_kept_ones(aseil):
    cfg, ref = aseil
    s = coarse_settings()
    r = optimize(cfg, s, 13, keep=ref, reference=ref)
    assert len(r.cameras) == 13 and r.surfaces[:10] == ("kept",) * 10
    np.testing.assert_array_equal(r.cameras.positions[:10], ref.positions)
    np.testing.assert_array_equal(r.cameras.rotations[:10], ref.rotations)
    assert r.after.key() > r.before.key()


def test_bad_budgets_are_rejected(aseil):
    cfg, ref = aseil
    with pytest.raises(ValueError):
        optimize(cfg, coarse_settings(), 0)
    with pytest.raises(ValueError):
        optimize(cfg, coarse_settings(), 5, keep=ref)
