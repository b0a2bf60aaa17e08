"""Camera files (configs/cameras/*.yaml) and the analysis file: content, poses, validation errors."""
from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from sim.config import ConfigError
from sim.dop.cameras import CameraArray, camera_entries
from sim.dop.config import CAMERA_DIR, load_analysis, load_camera_file

TABLE6 = [
    (-4.853995, 5.619800, 3.395093), (-4.173877, 3.953969, 3.383460), (-4.773333, 2.288210, 3.340947),
    (-4.853995, -1.311777, 3.318943), (-4.798242, 0.6756070, 3.327053), (-1.127673, -1.624753, 3.596775),
    (2.396973, -1.749930, 3.660483), (2.3911163, 0.7045230, 3.656286), (2.410183, 2.483713, 3.707655),
    (2.184218, 5.220389, 3.700000),
]


def test_aseil_file_is_table6_aimed_at_the_point_1m_above_the_origin():
    cfg = load_camera_file(CAMERA_DIR / "aseil.yaml")
    cams = CameraArray.from_config(cfg)
    np.testing.assert_allclose(cams.positions, TABLE6)
    assert (cfg.sensor.hfov_deg, cfg.sensor.vfov_deg, cfg.sensor.resolution_px) == (46.0, 30.0, (640, 480))
    aim = np.array([0.0, 0.0, 1.0])
    to_aim = (aim - cams.positions) / np.linalg.norm(aim - cams.positions, axis=1, keepdims=True)
    np.testing.assert_allclose(cams.forward, to_aim, atol=1e-12)
    np.testing.assert_allclose(np.einsum("nij,nik->njk", cams.rotations, cams.rotations), np.broadcast_to(np.eye(3), (10, 3, 3)), atol=1e-12)
    assert np.allclose(np.linalg.det(cams.rotations), 1.0)
    assert np.allclose(cams.rotations[:, 2, 0], 0.0)  # image rows level: camera x axis horizontal
    assert cfg.room.ceiling_m == 3.7 and cfg.flyable_zone.x_m == (-1.5, 2.0) and cfg.flyable_zone.y_m == (-1.5, 1.0)


def test_what_if_files_double_the_cameras():
    base = CameraArray.from_config(load_camera_file(CAMERA_DIR / "aseil.yaml"))
    same = CameraArray.from_config(load_camera_file(CAMERA_DIR / "aseil_double_same_aim.yaml"))
    fov = CameraArray.from_config(load_camera_file(CAMERA_DIR / "aseil_double_fov.yaml"))
    assert len(same) == len(fov) == 20
    np.testing.assert_allclose(same.rotations[0::2], base.rotations)
    np.testing.assert_allclose(same.rotations[1::2], base.rotations)
    np.testing.assert_allclose(fov.positions[0::2], base.positions)
    left, right = fov.forward[0::2], fov.forward[1::2]
    # the pair is 2 x 23 deg apart, symmetric about the original optical axis, with a shared image-vertical axis
    np.testing.assert_allclose(np.degrees(np.arccos(np.sum(left * right, axis=1))), 46.0, atol=1e-9)
    mid = (left + right) / np.linalg.norm(left + right, axis=1, keepdims=True)
    np.testing.assert_allclose(mid, base.forward, atol=1e-12)
    np.testing.assert_allclose(fov.rotations[0::2, :, 1], base.rotations[:, :, 1], atol=1e-12)


def test_vertical_split_what_if_tilts_pairs_about_the_image_horizontal_axis():
    base = CameraArray.from_config(load_camera_file(CAMERA_DIR / "aseil.yaml"))
    v = CameraArray.from_config(load_camera_file(CAMERA_DIR / "aseil_double_vfov.yaml"))
    up, down = v.forward[0::2], v.forward[1::2]
    np.testing.assert_allclose(np.degrees(np.arccos(np.sum(up * down, axis=1))), 30.0, atol=1e-9)
    assert (up[:, 2] > base.forward[:, 2]).all() and (down[:, 2] < base.forward[:, 2]).all()
    mid = (up + down) / np.linalg.norm(up + down, axis=1, keepdims=True)
    np.testing.assert_allclose(mid, base.forward, atol=1e-12)
    np.testing.assert_allclose(v.rotations[0::2, :, 0], base.rotations[:, :, 0], atol=1e-12)


def test_orientation_forms_round_trip(tmp_path):
    """camera_entries() writes yaw/pitch/roll; reading them back gives the same rotations,
    also for an explicit rotation matrix and a camera looking straight down."""
    cfg = load_camera_file(CAMERA_DIR / "aseil_double_fov.yaml")
    cams = CameraArray.from_config(cfg)
    data = yaml.safe_load((CAMERA_DIR / "aseil.yaml").read_text())
    data["cameras"] = camera_entries(cams)
    data["cameras"].append({"name": "down", "position_m": [0, 0, 3.5], "orientation_deg": {"yaw": 30, "pitch": -90, "roll": 10}})
    r = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]], dtype=float)  # right = -y, down = -z, forward = +x
    data["cameras"].append({"name": "mat", "position_m": [0, 0, 2], "rotation_world_from_camera": r.tolist()})
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(data))
    back = CameraArray.from_config(load_camera_file(p))
    np.testing.assert_allclose(back.rotations[:20], cams.rotations, atol=1e-4)
    np.testing.assert_allclose(back.forward[20], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(back.rotations[21], r)
    again = CameraArray.from_config(load_camera_file(_write(tmp_path, {**data, "cameras": camera_entries(back)})))
    np.testing.assert_allclose(again.rotations, back.rotations, atol=1e-4)


def _write(tmp_path, data, name="bad.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return p


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d["sensor"].update(hfov_deg=-5), "sensor.hfov_deg"),
    (lambda d: d["sensor"].update(resolution_px=[0, 480]), "sensor.resolution_px"),
    (lambda d: d["room"].update(x_m=[3, -5]), "room"),
    (lambda d: d["cameras"][2].update(position_m=[40, 0, 3]), "(root)"),
    (lambda d: d["cameras"][0].update(aim_point_m=[0, 0, 1], orientation_deg={"yaw": 0, "pitch": 0}), "cameras.0"),
    (lambda d: d["cameras"][1].update(position_m=[0, 0, float("nan")]), "cameras.1.position_m.2"),
    (lambda d: d.update(colour="red"), "colour"),
    (lambda d: d["cameras"][1].update(rotation_world_from_camera=[[1, 0, 0], [0, 1, 0], [0, 0, 2]]), "cameras.1"),
])
def test_bad_camera_file_names_file_and_field(tmp_path, mutate, field):
    data = yaml.safe_load((CAMERA_DIR / "aseil.yaml").read_text())
    mutate(data)
    p = _write(tmp_path, data)
    with pytest.raises(ConfigError) as e:
        load_camera_file(p)
    assert str(p) in str(e.value) and f"field '{field}" in str(e.value)


def test_extends_reports_errors_against_the_right_file(tmp_path):
    base = yaml.safe_load((CAMERA_DIR / "aseil.yaml").read_text())
    base["sensor"]["vfov_deg"] = 200
    b = _write(tmp_path, base, "base.yaml")
    child = _write(tmp_path, {"extends": "base.yaml", "cameras": [{"name": "x", "position_m": [0, 0, 3]}]}, "child.yaml")
    with pytest.raises(ConfigError) as e:
        load_camera_file(child)
    assert f"{b}: field 'sensor.vfov_deg'" in str(e.value)
    with pytest.raises(ConfigError, match="cannot read"):
        load_camera_file(tmp_path / "missing.yaml")


def test_analysis_file_loads_and_validates(tmp_path):
    an = load_analysis()
    assert an.map.heights_m == [0.5, 1.2, 1.8, 2.5] and an.map.extra_heights_m == [-1.0, -2.0]
    assert an.exchange.peak_height_m == 2.8 and an.min_cameras.pseudorange == 3
    data = yaml.safe_load((CAMERA_DIR / "dop_analysis.yaml").read_text())
    data["placement"]["refine"]["max_sweeps"] = -1
    with pytest.raises(ConfigError, match=r"field 'placement.refine.max_sweeps'"):
        load_analysis(_write(tmp_path, data))


def test_every_camera_file_in_the_config_dir_loads():
    files = sorted(p for p in CAMERA_DIR.glob("*.yaml") if p.name != "dop_analysis.yaml")
    assert {p.name for p in files} >= {"aseil.yaml", "aseil_double_same_aim.yaml", "aseil_double_fov.yaml",
                                       "aseil_double_vfov.yaml"}
    for p in files:
        assert len(CameraArray.from_config(load_camera_file(p))) >= 1
        assert math.isfinite(load_camera_file(p).sensor.sigma_rad)
