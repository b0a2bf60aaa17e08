"""`qball dop` end to end: map / trajectory / optimize actions, outputs and one-line errors."""
from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from backend.cli import main
from sim.dop.cameras import CameraArray
from sim.dop.config import CAMERA_DIR, load_camera_file

REQUIRED = ("tracked_fraction", "pdop_median", "hdop_median", "vdop_median", "pdop_max")


@pytest.fixture(scope="module")
def analysis(tmp_path_factory):
    """The project's analysis file with coarse grids so the CLI runs in about a second."""
    d = yaml.safe_load((CAMERA_DIR / "dop_analysis.yaml").read_text())
    d["map"].update(grid_points=40, zone_spacing_m=0.25)
    d["placement"].update(sample_spacing_m=0.5, sample_heights_m=[0.5, 1.5, 2.5])
    d["placement"]["mounts"].update(wall_spacing_m=1.0, ceiling_spacing_m=2.0)
    d["placement"]["aims"]["grid"] = [2, 2]
    d["placement"]["refine"].update(max_sweeps=3, max_evaluations=300)
    p = tmp_path_factory.mktemp("cfg") / "coarse.yaml"
    p.write_text(yaml.safe_dump(d))
    return str(p)


@pytest.mark.slow
def test_map_writes_json_with_the_required_keys_and_figures(tmp_path, analysis, capsys):
    out, js = tmp_path / "maps", tmp_path / "maps.json"
    rc = main(["dop", "--analysis", analysis, "--heights", "0.5,1.2,1.8,2.5", "--out", str(out), "--json", str(js)])
    assert rc == 0
    data = json.loads(js.read_text())
    assert set(data["per_height"]) == {"0.5", "1.2", "1.8", "2.5"}
    for h, st in data["per_height"].items():
        for k in REQUIRED:
            assert k in st
        assert 0.0 <= st["tracked_fraction"] <= 1.0
    assert data["model"] == "pseudorange" and data["ideal"] is False
    for f in ("pdop_maps.png", "hdop_maps.png", "vdop_maps.png", "visible_cameras.png", "maps.npz", "summary.json"):
        assert (out / f).stat().st_size > 0
    with np.load(out / "maps.npz") as z:
        assert z["pdop"].shape == (4, 40, 40) and z["count"].shape == (4, 40, 40)
    assert "z=2.5 m" in capsys.readouterr().out


def test_map_action_word_ideal_bearing_and_negative_heights(tmp_path, analysis):
    js = tmp_path / "b.json"
    assert main(["dop", "map", "--analysis", analysis, "--ideal", "--model", "bearing", "--heights=-1,-2",
                 "--no-figures", "--json", str(js)]) == 0
    data = json.loads(js.read_text())
    assert data["model"] == "bearing" and data["ideal"] is True and data["min_cameras"] == 2
    assert set(data["per_height"]) == {"-1", "-2"}
    assert data["per_height"]["-1"]["tracked_fraction"] == 1.0
    assert 1e-4 < data["per_height"]["-1"]["pdop_median"] < 0.1  # metres


def test_doubled_fov_file_via_cameras(tmp_path, analysis):
    js = tmp_path / "d.json"
    assert main(["dop", "--cameras", str(CAMERA_DIR / "aseil_double_fov.yaml"), "--analysis", analysis,
                 "--heights", "1.2", "--no-figures", "--json", str(js)]) == 0
    assert json.loads(js.read_text())["cameras"] == 20


def test_trajectory_exchange_and_a_recording(tmp_path, analysis):
    js = tmp_path / "t.json"
    assert main(["dop", "trajectory", "--analysis", analysis, "--ideal", "--out", str(tmp_path / "t"), "--json", str(js)]) == 0
    data = json.loads(js.read_text())
    assert set(data["per_vehicle"]) == {"Qball A", "Qball B"}
    a = data["per_vehicle"]["Qball A"]
    assert a["tracked_fraction"] == 1.0 and a["vdop_hdop_ratio_max"] > a["vdop_hdop_ratio_min"] > 0
    assert data["exchange"]["obstacle_gap_m"] > 0
    assert (tmp_path / "t" / "trajectory_dop.png").stat().st_size > 0
    rec = tmp_path / "rec.csv"
    rec.write_text("t,mocap_x,mocap_y,mocap_z\n0,0,0,0.5\n0.1,0.1,0,0.6\n0.2,,,\n0.3,0.2,0,0.7\n")
    js2 = tmp_path / "r.json"
    assert main(["dop", "trajectory", str(rec), "--analysis", analysis, "--no-figures", "--json", str(js2)]) == 0
    assert json.loads(js2.read_text())["per_vehicle"]["rec.csv"]["points"] == 3


def test_optimize_writes_a_loadable_camera_file_and_before_after(tmp_path, analysis, capsys):
    js, out = tmp_path / "o.json", tmp_path / "o"
    rc = main(["dop", "optimize", "--cameras-budget", "10", "--analysis", analysis, "--json", str(js), "--out", str(out),
               "--no-figures"])
    assert rc == 0
    data = json.loads(js.read_text())
    assert data["budget"] == 10 and len(data["camera_set"]["cameras"]) == 10
    assert data["after"]["tracked_fraction"] >= data["before"]["tracked_fraction"]
    key = [k for k in data["after"] if k.startswith("pdop_p")][0]
    assert (data["after"]["tracked_fraction"], -data["after"][key]) > (data["before"]["tracked_fraction"], -data["before"][key])
    cfg = load_camera_file(out / "cameras_optimized.yaml")
    assert len(CameraArray.from_config(cfg)) == 10
    assert "[dop optimize]" in capsys.readouterr().err  # progress on stderr
    js2 = tmp_path / "m.json"
    assert main(["dop", "--cameras", str(out / "cameras_optimized.yaml"), "--analysis", analysis, "--heights", "1.2",
                 "--no-figures", "--json", str(js2)]) == 0


@pytest.mark.parametrize("argv, needle", [
    (["dop", "--cameras", "/nonexistent/cams.yaml"], "cannot read"),
    (["dop", "--heights", "0.5,abc"], "--heights"),
    (["dop", "--heights", ""], "--heights"),
    (["dop", "--grid", "x"], "--grid"),
    (["dop", "--model", "sonar"], "--model"),
    (["dop", "optimize", "--cameras-budget", "0"], ">= 1"),
    (["dop", "optimize", "--cameras-budget", "two"], "integer"),
    (["dop", "optimize"], "--cameras-budget"),
    (["dop", "optimize", "--cameras-budget", "8", "--keep-existing"], "exceed"),
    (["dop", "--cameras-budget", "5"], "optimize"),
    (["dop", "trajectory", "/nonexistent/path.csv"], "no such file"),
    (["dop", "map", "extra"], "unexpected"),
    (["dop", "bogus"], "unknown action"),
])
def test_bad_input_is_one_line_and_exit_2(argv, needle, capsys, analysis):
    rc = main(argv + ["--analysis", analysis, "--no-figures"])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1 and needle in err and "Traceback" not in err


def test_bad_camera_file_value_is_one_line(tmp_path, capsys, analysis):
    d = yaml.safe_load((CAMERA_DIR / "aseil.yaml").read_text())
    d["sensor"]["hfov_deg"] = "wide"
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(d))
    assert main(["dop", "--cameras", str(p), "--analysis", analysis]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(p) in err and "sensor.hfov_deg" in err
