"""`qball diagnose`: the command, its files, its one-line errors; the thesis .mat; the height mapping; ties."""
import json

import numpy as np
import pytest
import scipy.io

from backend.cli import main
from sim.config import CONFIG_DIR, load_sim_config
from sim.control.gains import load_gains
from sim.diagnosis import DiagnosisError, diagnose, render_report
from sim.diagnosis.canonical import apply_effects
from sim.diagnosis.generate import fly, generate_cases
from sim.matimport import load_layout
from sim.mission import WaypointMission, WaypointSpec
from sim.recording import Recording, write_recording
from sim.readers import read_recording

pytestmark = pytest.mark.slow       # the diagnose command on generated flights


@pytest.fixture(scope="module")
def wind_csv(tmp_path_factory):
    c = generate_cases(0, names=["wind"])[0]
    path = tmp_path_factory.mktemp("diag") / "wind.csv"
    write_recording(path, c.recording.without_truth())
    return path


def _one_line_error(capsys, argv):
    rc = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and "Traceback" not in err[0] and err[0].startswith("qball diagnose: error:"), err
    return err[0]


def test_cli_writes_json_and_report(wind_csv, tmp_path, capsys):
    out, rep = tmp_path / "d.json", tmp_path / "d.html"
    assert main(["diagnose", str(wind_csv), "--json", str(out), "--report", str(rep)]) == 0
    res = json.loads(out.read_text())
    assert res["recording"] == "wind.csv"
    assert res["findings"][0]["effect"] == "wind"
    assert "wind" in capsys.readouterr().out
    page = rep.read_text()
    assert page.startswith("<!DOCTYPE html>") and page.count("data:image/png;base64,") >= 3
    assert "src=\"http" not in page and "<script" not in page          # self-contained
    assert "steady horizontal force" in page


def test_cli_prints_json_without_json_option(wind_csv, capsys):
    assert main(["diagnose", str(wind_csv), "--quiet"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert {"recording", "nominal", "mismatches", "findings", "unexplained_rmse"} <= set(res)
    # the replays with the vehicle's trim at each start, beside the plain ones (diagnosis.md)
    trim = res["nominal"]["replay"]["with_trim"]
    assert trim["window_s"] == 1.0 and trim["replays"] > 0 and trim["attitude_rmse_deg"] >= 0.0


def test_cli_shows_progress_on_stderr(wind_csv, capsys):
    assert main(["diagnose", str(wind_csv), "--json", "/dev/null"]) == 0
    assert "100 %" in capsys.readouterr().err


def test_unusable_files_give_one_line_errors(tmp_path, capsys):
    t = np.arange(0, 30, 0.005)
    pwm = {f"pwm{i}": np.full(len(t), 0.078) for i in range(1, 5)}
    cases = {
        "no_pwm.csv": Recording({"t": t, "acc_z": np.full(len(t), 9.81)}),
        "short.csv": Recording({"t": t[:800], **{k: v[:800] for k, v in pwm.items()},
                                **{c: np.zeros(800) for c in ("acc_x", "acc_y", "acc_z", "gyro_x", "gyro_y", "gyro_z")}}),
        "no_motion.csv": Recording({"t": t, **pwm}),
        "on_the_floor.csv": Recording({"t": t, **{k: np.full(len(t), 0.05) for k in pwm},
                                       **{c: np.zeros(len(t)) for c in ("acc_x", "acc_y", "gyro_x", "gyro_y", "gyro_z")},
                                       "acc_z": np.full(len(t), 9.81)}),
    }
    for name, rec in cases.items():
        write_recording(tmp_path / name, rec)
    # the readers (sim/readers) say what the file is not: a recording needs t and pwm1..
    msg = _one_line_error(capsys, ["diagnose", str(tmp_path / "no_pwm.csv")])
    assert "no_pwm.csv" in msg and "pwm1" in msg
    assert "too short" in _one_line_error(capsys, ["diagnose", str(tmp_path / "short.csv")])
    assert "no motion data" in _one_line_error(capsys, ["diagnose", str(tmp_path / "no_motion.csv")])
    assert "no flight" in _one_line_error(capsys, ["diagnose", str(tmp_path / "on_the_floor.csv")])
    (tmp_path / "garbage.csv").write_text("t,pwm1,pwm2\n1,abc,3\n")
    _one_line_error(capsys, ["diagnose", str(tmp_path / "garbage.csv")])
    (tmp_path / "empty.csv").write_text("")
    _one_line_error(capsys, ["diagnose", str(tmp_path / "empty.csv")])
    (tmp_path / "bad.mat").write_bytes(b"not a mat file")
    _one_line_error(capsys, ["diagnose", str(tmp_path / "bad.mat")])
    assert "no such file" in _one_line_error(capsys, ["diagnose", str(tmp_path / "missing.csv")]).lower()
    _one_line_error(capsys, ["diagnose", str(tmp_path / "no_pwm.csv"), "--vehicle", str(tmp_path / "nope.yaml")])


def test_api_refuses_truth_and_garbage():
    t = np.arange(0, 30, 0.005)
    rec = Recording({"t": t, **{f"pwm{i}": np.full(len(t), 0.078) for i in range(1, 5)}})
    with pytest.raises(DiagnosisError, match="no motion data"):
        diagnose(rec)
    from sim.diagnosis.signals import check_columns
    with pytest.raises(DiagnosisError, match="true_"):
        check_columns(Recording({"t": t, **{f"pwm{i}": t for i in range(1, 5)}, "true_z": t}))


def test_generate_writes_recordings_and_manifest(tmp_path, capsys):
    out = tmp_path / "proof"
    assert main(["diagnose", "generate", "--out", str(out), "--seed", "3", "--cases", "mass_error,clean_101",
                 "--quiet"]) == 0
    man = json.loads((out / "manifest.json").read_text())
    assert man["seed"] == 3 and [c["name"] for c in man["cases"]] == ["mass_error", "clean_101"]
    assert man["cases"][0]["effects"] == {"mass_error": {"mass_kg": 1.55}}
    rec = read_recording(out / "mass_error.csv")
    assert not any(n.startswith("true_") for n in rec.names)
    capsys.readouterr()
    assert main(["diagnose", str(out / "mass_error.csv"), "--json", str(tmp_path / "m.json"), "--quiet"]) == 0
    assert json.loads((tmp_path / "m.json").read_text())["findings"][0]["effect"] == "mass_error"
    # the same flight against a nominal vehicle that already knows its true mass: nothing left to find
    vehicle = tmp_path / "heavy.yaml"
    vehicle.write_text((CONFIG_DIR / "vehicle" / "qball_x4.yaml").read_text().replace("mass_kg: 1.4", "mass_kg: 1.55"))
    assert main(["diagnose", str(out / "mass_error.csv"), "--vehicle", str(vehicle), "--json", str(tmp_path / "h.json"),
                 "--quiet"]) == 0
    assert json.loads((tmp_path / "h.json").read_text())["findings"] == []
    assert "unknown case" in _one_line_error(capsys, ["diagnose", "generate", "--out", str(out), "--cases", "nope"])
    assert "--out" in _one_line_error(capsys, ["diagnose", "generate"])


def _short_scenario2():
    """Thesis flight test 2 with shorter hovers: 0.5 -> 1.0 -> 1.5 -> 1.0 -> 0.5 m, Optitrack height error on."""
    wps = [WaypointSpec(x_m=0, y_m=0, height_m=h, wait_s=7.0) for h in (0.5, 1.0, 1.5, 1.0, 0.5)]
    m = WaypointMission(name="scenario2_short", waypoints=wps, duration_s=60.0, land_at_end=True)
    sim = apply_effects(load_sim_config(), {"mocap_height_scale": {"scale": 1.26, "offset_m": 0.13}})
    return fly(m, sim, load_gains(), 11)


def test_thesis_height_mapping_is_reproduced_and_superseded():
    from sim.analysis.step_metrics import height_mapping_factors
    rec = _short_scenario2()
    res = diagnose(rec)
    f = res["findings"][0]
    assert f["effect"] == "mocap_height_scale"
    assert abs(f["parameters"]["scale"] - 1.26) < 0.02 and abs(f["parameters"]["offset_m"] - 0.13) < 0.02
    hm = res["height_mapping"]
    thesis = height_mapping_factors(rec.without_truth())
    # the same numbers (the JSON rounds to 6 digits)
    assert [b["k_map"] for b in hm["by_height_command"]] == pytest.approx([b["k_map"] for b in thesis], abs=1.5e-6)
    assert len(thesis) == 3
    for b in hm["by_height_command"]:
        assert abs(b["k_fit"] - b["k_map"]) < 0.01       # one line reproduces every band's factor
    assert hm["superseded_by"]["effect"] == "mocap_height_scale"


def _to_mat(rec: Recording, path):
    lay = load_layout()
    n = len(rec)
    data = np.zeros((51, n))
    for c in lay.columns:
        if c.name in rec:
            data[c.row - 1] = np.nan_to_num(rec[c.name] / c.scale, nan=0.0) if c.name.startswith("mocap") \
                else rec[c.name] / c.scale
    scipy.io.savemat(path, {"qball_data": data})


def test_thesis_mat_file_is_diagnosed(tmp_path, capsys):
    rec = _short_scenario2()
    _to_mat(rec, tmp_path / "flight.mat")
    out = tmp_path / "mat.json"
    assert main(["diagnose", str(tmp_path / "flight.mat"), "--json", str(out), "--quiet"]) == 0
    res = json.loads(out.read_text())
    assert res["findings"] and res["findings"][0]["effect"] == "mocap_height_scale"


def test_hover_cannot_tell_cg_offset_from_motor_gains():
    m = WaypointMission(name="hover", waypoints=[WaypointSpec(x_m=0, y_m=0, height_m=0.6)], duration_s=30.0)
    rec = fly(m, apply_effects(load_sim_config(), {"cg_offset": {"dx_m": 0.006, "dy_m": -0.004}}), load_gains(), 5)
    res = diagnose(rec)
    f = res["findings"][0]
    assert f["effect"] == "cg_offset" and "motor_gain_mismatch" in f["indistinguishable_from"]
    assert "tell this apart from motor_gain_mismatch" in f["summary"]


def test_progress_reaches_one_and_report_renders_clean_flight():
    c = generate_cases(0, names=["clean_101"])[0]
    seen = []
    res = diagnose(c.recording, progress=lambda f, msg: seen.append(f))
    assert seen[-1] == 1.0 and all(0 <= f <= 1 for f in seen)
    page = render_report(res, c.recording)
    assert "fits this recording within the sensor noise" in page


def test_without_motion_capture_the_imu_still_finds_a_weak_rotor():
    c = generate_cases(0, names=["motor_gain_mismatch"])[0]
    rec = c.recording.without_truth()
    rec = Recording({k: v for k, v in rec.columns.items() if not k.startswith("mocap_")}, rec.meta)
    res = diagnose(rec)
    assert res["findings"][0]["effect"] == "motor_gain_mismatch"
    assert abs(res["findings"][0]["parameters"]["d3"] + 0.07) < 0.015
    assert {"mocap_latency", "gyro_bias", "ground_effect"} <= set(res["selection"]["untestable"])


def test_without_imu_the_motion_capture_stands_in():
    c = generate_cases(0, names=["ground_effect"])[0]
    rec = c.recording.without_truth()
    rec = Recording({k: v for k, v in rec.columns.items() if not k.startswith(("acc_", "gyro_"))}, rec.meta)
    res = diagnose(rec)
    assert [f["effect"] for f in res["findings"]] == ["ground_effect"]
    assert abs(res["findings"][0]["parameters"]["radius_m"] - 0.18) < 0.02
    assert any("no IMU" in n for n in res["data"]["notes"])
