"""Exchange path generator, trajectory readers, maps and trajectory DOP (sim/dop)."""
from __future__ import annotations

import gzip
import json

import numpy as np
import pytest

from sim.dop.cameras import CameraArray
from sim.dop.config import load_analysis, load_camera_file
from sim.dop.exchange import clearances, exchange_paths, min_jerk
from sim.dop.maps import room_map, summarize, trajectory_dop, zone_map
from sim.dop.trajectory_io import TrajectoryError, load_trajectory


@pytest.fixture(scope="module")
def an():
    return load_analysis()


@pytest.fixture(scope="module")
def aseil():
    cfg = load_camera_file()
    return cfg, CameraArray.from_config(cfg)


def test_exchange_paths_swap_places_climb_to_the_peak_and_keep_clear(an, aseil):
    cfg, _ = aseil
    e = an.exchange
    p = exchange_paths(e)
    np.testing.assert_allclose(p.a[0], e.start_a_m, atol=1e-12)
    np.testing.assert_allclose(p.a[-1], e.start_b_m, atol=1e-12)
    np.testing.assert_allclose(p.b[0], e.start_b_m, atol=1e-12)
    np.testing.assert_allclose(p.b[-1], e.start_a_m, atol=1e-12)
    assert p.a[:, 2].max() == pytest.approx(e.peak_height_m, abs=1e-3)
    gaps = clearances(p, e)
    assert gaps["obstacle_gap_m"] > 0 and gaps["vehicle_gap_m"] > 0
    z = cfg.flyable_zone
    for q in (p.a, p.b):
        assert (q[:, 0] >= z.x_m[0]).all() and (q[:, 0] <= z.x_m[1]).all()
        assert (q[:, 1] >= z.y_m[0]).all() and (q[:, 1] <= z.y_m[1]).all()
    # at rest at both ends, smooth in between (finite differences of a smooth curve stay small)
    dt = p.t[1] - p.t[0]
    v = np.diff(p.a, axis=0) / dt
    acc = np.diff(v, axis=0) / dt
    assert np.linalg.norm(v[0]) < 1e-3 and np.linalg.norm(v[-1]) < 1e-3
    assert np.abs(acc).max() < 1.0
    # the two pass on opposite sides of the obstacle (sign of the 2-D cross product with the chord)
    mid = len(p.t) // 2
    c = np.subtract(e.start_b_m, e.start_a_m)[:2]
    side = lambda q: np.sign(c[0] * q[1] - c[1] * q[0])  # noqa: E731
    assert side(p.a[mid, :2]) == -side(p.b[mid, :2]) != 0


def test_min_jerk_profile():
    tau = np.linspace(0, 1, 101)
    s = min_jerk(tau)
    assert s[0] == 0 and s[-1] == 1 and np.all(np.diff(s) >= 0)
    assert min_jerk(np.array([0.5]))[0] == pytest.approx(0.5)


def test_a_colliding_exchange_is_rejected(an):
    bad = an.exchange.model_copy(update={"peak_height_m": 1.0, "lateral_offset_m": 0.05})
    with pytest.raises(ValueError, match="collides"):
        exchange_paths(bad)


def test_read_recording_csv_uses_mocap_and_skips_lost_samples(tmp_path):
    p = tmp_path / "rec.csv"
    p.write_text("# vehicle: qball_x4\n# rate_hz: 200\n"
                 "t,pwm1,pwm2,pwm3,pwm4,mocap_x,mocap_y,mocap_z,true_x,true_y,true_z\n"
                 "0.0,0.05,0.05,0.05,0.05,0.1,0.2,0.3,9,9,9\n"
                 "0.005,0.05,0.05,0.05,0.05,,,,9,9,9\n"
                 "0.010,0.05,0.05,0.05,0.05,0.4,0.5,0.6,9,9,9\n")
    t, pts = load_trajectory(p)
    np.testing.assert_allclose(t, [0.0, 0.01])
    np.testing.assert_allclose(pts, [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])
    g = tmp_path / "sim.csv.gz"
    with gzip.open(g, "wt") as f:
        f.write("t,true_x,true_y,true_z\n0,1,2,3\n1,4,5,6\n")
    t, pts = load_trajectory(g)
    np.testing.assert_allclose(pts, [[1, 2, 3], [4, 5, 6]])


def test_read_planned_paths_json_and_npz(tmp_path):
    xyz = np.array([[0, 0, 1], [1, 0, 1.5], [2, 0, 2.0]], dtype=float)
    forms = [
        {"t": [0, 1, 2], "x": xyz[:, 0].tolist(), "y": xyz[:, 1].tolist(), "z": xyz[:, 2].tolist()},
        {"position": xyz.tolist()},
        {"trajectory": {"t": [0, 1, 2], "points": xyz.tolist()}},
        xyz.tolist(),
    ]
    for i, obj in enumerate(forms):
        p = tmp_path / f"p{i}.json"
        p.write_text(json.dumps(obj))
        t, pts = load_trajectory(p)
        np.testing.assert_allclose(pts, xyz)
        assert len(t) == 3
    n = tmp_path / "p.npz"
    np.savez(n, t=np.arange(3.0), position=xyz)
    np.testing.assert_allclose(load_trajectory(n)[1], xyz)


@pytest.mark.parametrize("name, text", [
    ("a.csv", "t,a,b\n0,1,2\n"),
    ("b.json", '{"foo": 1}'),
    ("c.json", "not json"),
    ("d.txt", "1 2 3"),
    ("e.json", "[[1, 2], [3, 4]]"),
])
def test_bad_path_files_raise_a_trajectory_error(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(TrajectoryError, match=str(p)):
        load_trajectory(p)
    with pytest.raises(TrajectoryError, match="no such file"):
        load_trajectory(tmp_path / "missing.csv")


def test_maps_have_the_grid_shape_and_zone_statistics(an, aseil):
    cfg, cams = aseil
    m = room_map(cams, cfg.room, 40, 1.2)
    assert m.result.pdop.shape == (40, 40) and m.result.count.shape == (40, 40)
    s = summarize(zone_map(cams, cfg.flyable_zone, 0.25, 1.2).result)
    for k in ("tracked_fraction", "pdop_median", "hdop_median", "vdop_median", "pdop_max"):
        assert s[k] is not None
    empty = summarize(zone_map(cams, cfg.flyable_zone, 0.5, 9.0).result)  # above the cameras: nothing in view
    assert empty["tracked_fraction"] == 0 and empty["pdop_median"] is None


def test_thesis_trends_hold_in_the_zone(aseil):
    """DOP degrades toward the camera plane; the FOV-limited case is worse than the ideal one and
    loses points where fewer than 3 cameras see them; VDOP grows faster than HDOP with height."""
    cfg, cams = aseil
    ideal = {z: summarize(zone_map(cams, cfg.flyable_zone, 0.1, z, ideal=True).result) for z in (0.5, 1.2, 1.8, 2.5)}
    fov = {z: summarize(zone_map(cams, cfg.flyable_zone, 0.1, z).result) for z in (0.5, 1.2, 1.8, 2.5)}
    assert ideal[2.5]["pdop_median"] > ideal[1.2]["pdop_median"]
    assert ideal[2.5]["vdop_median"] > ideal[2.5]["hdop_median"]
    assert ideal[2.5]["vdop_hdop_ratio_median"] > ideal[0.5]["vdop_hdop_ratio_median"]
    for z in ideal:
        assert fov[z]["pdop_max"] > ideal[z]["pdop_max"]
        assert fov[z]["tracked_fraction"] <= ideal[z]["tracked_fraction"]
    assert fov[2.5]["tracked_fraction"] < 1.0


def test_trajectory_dop_and_ratio(an, aseil):
    _, cams = aseil
    p = exchange_paths(an.exchange)
    tr = trajectory_dop(p.a, cams, p.t, ideal=True)
    assert tr.result.tracked.all()
    np.testing.assert_allclose(tr.result.ratio, tr.result.vdop / tr.result.hdop)
    s = tr.summary()
    assert s["height_max_m"] == pytest.approx(2.8, abs=1e-3) and s["vdop_hdop_ratio_max"] > 1.0
