"""DOP math (sim/dop/dop.py): analytic cases, invariances, FOV visibility, the bearing model.

Frame W (x North, y West, z Up), metres, throughout.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim.dop.cameras import CameraArray, rotation_from_yaw_pitch_roll, yaw_pitch_towards
from sim.dop.config import SensorConfig, load_camera_file
from sim.dop.dop import (bearing_covariance, evaluate, pseudorange_clock_dop, pseudorange_dop,
                         visibility)

SENSOR = SensorConfig(hfov_deg=46.0, vfov_deg=30.0, resolution_px=(640, 480))


def rig(positions, aim=(0.0, 0.0, 0.0), sensor=SENSOR) -> CameraArray:
    """Cameras at `positions`, each aimed at `aim`."""
    pos = np.asarray(positions, dtype=float)
    yaw, pitch = yaw_pitch_towards(pos, np.asarray(aim, dtype=float))
    return CameraArray.from_poses(pos, rotation_from_yaw_pitch_roll(yaw, pitch), sensor)


def random_rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


OCTA = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]


def test_six_cameras_on_the_axes_give_the_hand_derived_dop():
    """Six cameras at +-x, +-y, +-z, unit distance from the point p = 0.

    The lines of sight are u = -e_x, +e_x, -e_y, +e_y, -e_z, +e_z, so
    H^T H = sum u u^T = 2 I and G = (H^T H)^-1 = I / 2:
      PDOP = GDOP = sqrt(3/2),  HDOP = sqrt(1/2 + 1/2) = 1,  VDOP = sqrt(1/2).
    Every camera looks at p, so the FOV-limited result is the same.
    """
    cams = rig(OCTA)
    for ideal in (True, False):
        r = pseudorange_dop(np.zeros((1, 3)), cams, ideal=ideal)
        assert r.tracked[0] and r.count[0] == 6
        assert r.pdop[0] == pytest.approx(math.sqrt(1.5), rel=1e-12)
        assert r.gdop[0] == pytest.approx(math.sqrt(1.5), rel=1e-12)
        assert r.hdop[0] == pytest.approx(1.0, rel=1e-12)
        assert r.vdop[0] == pytest.approx(math.sqrt(0.5), rel=1e-12)
        assert r.ratio[0] == pytest.approx(math.sqrt(0.5), rel=1e-12)


def test_three_orthogonal_cameras_give_pdop_sqrt3():
    """Cameras on the +x, +y, +z axes: H = -I, H^T H = I, so PDOP = sqrt(3), HDOP = sqrt(2), VDOP = 1."""
    r = pseudorange_dop(np.zeros((1, 3)), rig(OCTA[::2]), ideal=True)
    assert (r.pdop[0], r.hdop[0], r.vdop[0]) == pytest.approx((math.sqrt(3), math.sqrt(2), 1.0), rel=1e-12)


def test_duplicating_every_camera_divides_every_dop_by_sqrt2():
    """Two identical cameras per spot: H^T H doubles, G halves, every DOP / sqrt(2) (ideal case)."""
    cfg = load_camera_file()
    cams = CameraArray.from_config(cfg)
    pts = np.random.default_rng(1).uniform([-1.5, -1.5, -2.0], [2.0, 1.0, 2.8], (500, 3))
    one = pseudorange_dop(pts, cams, ideal=True)
    two = pseudorange_dop(pts, cams.concat(cams), ideal=True)
    assert one.tracked.all() and two.tracked.all()
    for k in ("gdop", "pdop", "hdop", "vdop"):
        np.testing.assert_allclose(getattr(two, k), getattr(one, k) / math.sqrt(2), rtol=1e-10)


def test_equal_weights_scale_dop_by_one_over_sqrt_w():
    cams = CameraArray.from_config(load_camera_file())
    pts = np.random.default_rng(2).uniform(-1, 1, (50, 3)) + [0, 0, 1]
    r1 = pseudorange_dop(pts, cams, ideal=True)
    r4 = pseudorange_dop(pts, cams, ideal=True, weights=np.full(len(cams), 4.0))
    np.testing.assert_allclose(r4.pdop, r1.pdop / 2, rtol=1e-12)


def test_dop_is_invariant_under_rotating_and_moving_the_whole_setup():
    """PDOP only depends on the relative geometry: any rigid motion of cameras + points keeps it,
    with and without the FOV (camera orientations move with the rig). HDOP and VDOP keep their
    meaning only for rotations about the vertical."""
    rng = np.random.default_rng(3)
    cams = CameraArray.from_config(load_camera_file())
    pts = rng.uniform([-1.5, -1.5, 0.0], [2.0, 1.0, 2.5], (400, 3))
    for ideal in (True, False):
        base = pseudorange_dop(pts, cams, ideal=ideal)
        r, t = random_rotation(rng), rng.normal(size=3)
        moved = pseudorange_dop(pts @ r.T + t, cams.transformed(r, t), ideal=ideal)
        np.testing.assert_array_equal(moved.tracked, base.tracked)
        np.testing.assert_allclose(moved.pdop[base.tracked], base.pdop[base.tracked], rtol=1e-8)
        rz = rot_z(0.7)
        spun = pseudorange_dop(pts @ rz.T + t, cams.transformed(rz, t), ideal=ideal)
        for k in ("hdop", "vdop"):
            np.testing.assert_allclose(getattr(spun, k)[base.tracked], getattr(base, k)[base.tracked], rtol=1e-8)


def test_a_point_behind_every_camera_is_untracked():
    cams = rig(OCTA[:4] + [(0, 0, 3)], aim=(0, 0, 0))  # all look toward the origin
    behind = np.array([[0.0, 0.0, 10.0]])  # above the top camera, behind it; far outside the others' FOV
    far_side = np.array([[5.0, 0.0, 0.0]])  # behind the +x camera, out of the others' 23 deg half-FOV
    for p in (behind, far_side):
        r = pseudorange_dop(p, cams)
        assert not r.tracked[0] and math.isnan(r.pdop[0])
    # a wall of cameras all looking North (+x): a point south of the wall is behind every one
    wall = CameraArray.from_poses([(0, y, z) for y in (-2, 0, 2) for z in (0.5, 2.5)],
                                  [rotation_from_yaw_pitch_roll(0.0, 0.0)] * 6, SENSOR)
    r = pseudorange_dop(np.array([[-2.0, 0.0, 1.5], [8.0, 0.0, 1.5]]), wall)
    assert r.count.tolist()[0] == 0 and not r.tracked[0] and r.tracked[1]
    assert pseudorange_dop(np.array([[-2.0, 0.0, 1.5]]), wall, ideal=True).tracked[0]


def test_fewer_than_three_cameras_is_untracked_and_ideal_ignores_fov():
    cams = rig(OCTA[:2])
    r = pseudorange_dop(np.zeros((1, 3)), cams, ideal=True)
    assert r.count[0] == 2 and not r.tracked[0] and np.isnan(r.pdop[0])
    back = rig([(1, 0, 0), (0, 1, 0), (0, 0, 1)], aim=(10, 10, 10))  # all look away from the origin
    assert not pseudorange_dop(np.zeros((1, 3)), back).tracked[0]
    assert pseudorange_dop(np.zeros((1, 3)), back, ideal=True).tracked[0]


class TestFovEdges:
    """Camera at the origin looking North (+x), image rows level: right = -y (East), down = -z."""

    th, tv = math.tan(math.radians(23.0)), math.tan(math.radians(15.0))
    cam = CameraArray.from_poses([[0, 0, 0]], [rotation_from_yaw_pitch_roll(0.0, 0.0)], SENSOR)
    eps = 1e-9

    def vis(self, *pts, cam=None):
        return visibility(np.array(pts, dtype=float), cam or self.cam)[0].tolist()

    def test_horizontal_edges(self):
        th, e = self.th, self.eps
        assert self.vis((1, th * (1 - e), 0), (1, -th * (1 - e), 0)) == [True, True]
        assert self.vis((1, th * (1 + e), 0), (1, -th * (1 + e), 0)) == [False, False]

    def test_vertical_edges_are_narrower(self):
        tv, th, e = self.tv, self.th, self.eps
        assert self.vis((1, 0, tv * (1 - e)), (1, 0, -tv * (1 - e))) == [True, True]
        assert self.vis((1, 0, tv * (1 + e)), (1, 0, -tv * (1 + e))) == [False, False]
        assert self.vis((1, 0, th * 0.9)) == [False]  # inside the horizontal half-angle, outside the vertical

    def test_corners_behind_and_on_the_lens(self):
        th, tv, e = self.th, self.tv, self.eps
        assert self.vis((2, 2 * th * (1 - e), 2 * tv * (1 - e))) == [True]
        assert self.vis((2, 2 * th * (1 + e), 2 * tv * (1 - e))) == [False]
        assert self.vis((-1, 0, 0), (0, 1, 0), (0, 0, 0)) == [False, False, False]
        assert self.vis((1e-3, 0, 0), (100, 0, 0)) == [True, True]  # range does not matter

    def test_pan_roll_and_pitch_move_the_rectangle(self):
        yaw = math.radians(30)
        turned = CameraArray.from_poses([[0, 0, 0]], [rotation_from_yaw_pitch_roll(yaw, 0.0)], SENSOR)
        assert self.vis((math.cos(yaw), math.sin(yaw), 0), (1, 0, 0), cam=turned) == [True, False]
        rolled = CameraArray.from_poses([[0, 0, 0]], [rotation_from_yaw_pitch_roll(0.0, 0.0, math.pi / 2)], SENSOR)
        # rolled 90 deg: the wide (46 deg) axis is now vertical
        assert self.vis((1, 0, 0.9 * self.th), (1, 0.9 * self.th, 0), cam=rolled) == [True, False]
        down = CameraArray.from_poses([[0, 0, 3]], [rotation_from_yaw_pitch_roll(0.0, -math.pi / 2)], SENSOR)
        assert self.vis((0, 0, 0), (0.5, 0, 0), (1.5, 0, 0), cam=down) == [True, True, False]


def test_bearing_covariance_matches_the_two_camera_hand_case_and_grows_with_distance():
    """Cameras on the +x and +y axes at distance d, both looking at p = 0:
    J = [(I - e_x e_x^T) + (I - e_y e_y^T)] / (d sigma)^2 = diag(1, 1, 2) / (d sigma)^2,
    so C = (d sigma)^2 diag(1, 1, 1/2): sigma_3D = d sigma sqrt(2.5), sigma_H = d sigma sqrt(2),
    sigma_V = d sigma / sqrt(2).  It scales linearly with d (covariance with d^2); the
    pseudorange DOP does not change with d at all."""
    sigma = SENSOR.sigma_rad
    for d in (0.5, 2.0, 8.0):
        cams = rig([(d, 0, 0), (0, d, 0)])
        r = bearing_covariance(np.zeros((1, 3)), cams)
        assert r.tracked[0] and r.count[0] == 2
        assert r.pdop[0] == pytest.approx(d * sigma * math.sqrt(2.5), rel=1e-12)
        assert r.hdop[0] == pytest.approx(d * sigma * math.sqrt(2.0), rel=1e-12)
        assert r.vdop[0] == pytest.approx(d * sigma / math.sqrt(2.0), rel=1e-12)
        assert not pseudorange_dop(np.zeros((1, 3)), cams).tracked[0]  # 2 cameras: no pseudorange fix
    cams = CameraArray.from_config(load_camera_file())
    pts = np.random.default_rng(4).uniform([-1.5, -1.5, 0.0], [2.0, 1.0, 2.5], (300, 3))
    aim = np.array(load_camera_file().default_aim_point_m)
    for k in (0.5, 2.0):  # scale the whole rig about the aim point
        scaled = CameraArray(cams.positions * k + (1 - k) * aim, cams.rotations, cams.tan_half_h, cams.tan_half_v, cams.sigma_rad)
        p2 = pts * k + (1 - k) * aim
        b0, b1 = bearing_covariance(pts, cams), bearing_covariance(p2, scaled)
        np.testing.assert_array_equal(b0.tracked, b1.tracked)
        np.testing.assert_allclose(b1.pdop[b0.tracked], k * b0.pdop[b0.tracked], rtol=1e-9)
        np.testing.assert_allclose(pseudorange_dop(p2, scaled).pdop, pseudorange_dop(pts, cams).pdop, rtol=1e-9, equal_nan=True)


def test_bearing_noise_comes_from_resolution_and_subpixel_factor():
    px = math.sqrt(math.radians(46) / 640 * math.radians(30) / 480)
    assert SENSOR.sigma_rad == pytest.approx(px)
    tenth = SENSOR.model_copy(update={"subpixel_factor": 0.1})
    assert tenth.sigma_rad == pytest.approx(0.1 * px)
    cams1, cams2 = rig(OCTA, sensor=SENSOR), rig(OCTA, sensor=tenth)
    r1, r2 = bearing_covariance(np.zeros((1, 3)), cams1), bearing_covariance(np.zeros((1, 3)), cams2)
    assert r2.pdop[0] == pytest.approx(0.1 * r1.pdop[0])


def _brute(points, cams, ideal, clock=False):
    vis = visibility(points, cams, ideal)
    out = np.full((len(points), 3), np.nan)
    for j, p in enumerate(points):
        d = p - cams.positions[vis[:, j]]
        if len(d) < (4 if clock else 3):
            continue
        u = d / np.linalg.norm(d, axis=1, keepdims=True)
        h = np.column_stack([u, np.ones(len(u))]) if clock else u
        if np.linalg.cond(h.T @ h) > 1e8:
            continue
        g = np.linalg.inv(h.T @ h)
        out[j] = np.sqrt([g[0, 0] + g[1, 1] + g[2, 2], g[0, 0] + g[1, 1], g[2, 2]])
    return out


@pytest.mark.parametrize("ideal", [True, False])
def test_vectorised_matches_a_per_point_loop(ideal):
    cams = CameraArray.from_config(load_camera_file())
    pts = np.random.default_rng(5).uniform([-5, -2, -2], [3, 6.6, 3.5], (400, 3))
    for fn, clock in ((pseudorange_dop, False), (pseudorange_clock_dop, True)):
        r = fn(pts, cams, ideal=ideal)
        ref = _brute(pts, cams, ideal, clock)
        ok = ~np.isnan(ref[:, 0])
        assert ok.sum() > 50
        np.testing.assert_array_equal(r.tracked[ok], True)
        np.testing.assert_allclose(np.column_stack([r.pdop, r.hdop, r.vdop])[ok], ref[ok], rtol=1e-8)


def test_evaluate_dispatches_and_rejects_unknown_models():
    cams = rig(OCTA)
    assert evaluate(np.zeros((1, 3)), cams, "bearing").model == "bearing"
    assert evaluate(np.zeros((1, 3)), cams, "pseudorange_clock").tracked[0]
    with pytest.raises(ValueError):
        evaluate(np.zeros((1, 3)), cams, "sonar")
