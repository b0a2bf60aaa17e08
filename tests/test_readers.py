"""Readers (sim/readers/): each format on real files where we have them, detection from content,
mapping by the vehicle file, round trips, and one clear error for a bad file.

Real files: ../shared/data/real beside the repository (CI clones it there); skipped when absent.
Expected values come from the bytes (xxd offsets given), the dataset's own files, or hand algebra.
"""
import json
import gzip
import shutil
import struct
import time
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from sim.readers import ReaderError, detect_format, read_recording
from sim.readers.parquet import write_parquet
from sim.recording import Recording, write_recording

REPO = Path(__file__).resolve().parents[1]
REAL = REPO.parent / "shared" / "data" / "real"
CF = REPO / "configs" / "vehicle" / "crazyflie21.yaml"
MOTOR = REAL / "crazypad" / "motor_data" / "normal_flight" / "E8_log00"
CTRL = REAL / "crazypad" / "controller_data" / "normal_flight" / "E8_log00"
MISFILED = REAL / "crazypad" / "motor_data" / "cut_propeller_M3_2mm" / "E9_log00"
NANO = REAL / "nanobench" / "B2_circle_slow_rep1.csv.gz"

real = pytest.mark.skipif(not (MOTOR.is_file() and NANO.is_file()),
                          reason=f"real flight data not found at {REAL} (shared/ beside the repository)")


# --------------------------------------------------------------------------- Crazyflie usdlog
@real
def test_usdlog_motor_layout_first_record_and_counts():
    rec = read_recording(MOTOR, vehicle=CF)
    assert rec.meta["source_format"] == "crazyflie_usdlog" and rec.meta["crc_ok"] == "True"
    # 88-byte records (2 id + 8 us + 8 x uint32 + uint16 + 11 x float) after a 397-byte header:
    # (229553 - 397 - 4 CRC) / 88 = 2604
    assert len(rec) == 2604
    # xxd at 0x18d: ff ff | 22 16 96 00 00 00 00 00 -> event 0xFFFF at 0x961622 us = 9.836066 s
    assert rec.meta["start_time_s"] == "9.836066"
    # 0x1b7: e3 0e -> pm.vbatMV 3811; 0x1b9: 3a fc 74 b8 -> stateEstimate.x = -5.8409e-5 m
    assert rec["battery_v"][0] == pytest.approx(3.811)
    assert rec["mocap_x"][0] == pytest.approx(struct.unpack("<f", bytes.fromhex("3afc74b8"))[0])
    assert all(rec[f"pwm{i}"][0] == 0 for i in range(1, 5))
    assert np.all(np.diff(rec["t"]) > 0)
    assert 100.0 < float(rec.meta["rate_hz"]) < 102.0       # 9.89 ms steps of the Crazyflie's us clock
    pwm = np.column_stack([rec[f"pwm{i}"] for i in range(1, 5)])
    assert pwm.min() >= 0 and pwm.max() <= 65535 and pwm.max() > 30000
    assert 3.0 < rec["battery_v"].min() < rec["battery_v"].max() < 4.3
    # battery compensation raises the duty at the motor above the mixer's request (about 8 % at 3.5 V)
    fly = rec["pwm_req1"] > 10000
    assert 1.02 < np.median(rec["pwm1"][fly] / rec["pwm_req1"][fly]) < 1.2
    notes = " | ".join(rec.meta["notes"])
    for said in ("no raw IMU", "no pitch in this log", "onboard estimator", "after battery compensation"):
        assert notes.count(said) == 1, said
    assert "mocap_pitch" not in rec and "gyro_x" not in rec


@real
def test_usdlog_controller_layout_has_gyro_no_motors():
    rec = read_recording(CTRL, vehicle=CF)
    assert len(rec) == 2606
    # no motor.mK: rebuilt with the firmware's mixer, m1 = thrust - roll/2 + pitch/2 + yaw (0..65535)
    c = {k: rec[f"log_controller_cmd_{k}"] for k in ("thrust", "roll", "pitch", "yaw")}
    m1 = np.clip(c["thrust"] - c["roll"] / 2 + c["pitch"] / 2 + c["yaw"], 0, 65535)
    m4 = np.clip(c["thrust"] + c["roll"] / 2 + c["pitch"] / 2 - c["yaw"], 0, 65535)
    assert np.allclose(rec["pwm1"], m1) and np.allclose(rec["pwm4"], m4) and np.nanmax(rec["pwm1"]) > 30000
    assert rec.meta["pwm_source"] == "mixer request (motor.mK)"
    # first record at rest: controller.accelz = 0.998647 g (decoded by hand: the float after the 13th
    # variable), so acc_z is the specific force, +9.79 m/s^2
    assert rec["acc_z"][0] == pytest.approx(0.998647 * 9.80665, rel=1e-5)
    assert abs(rec["gyro_x"][0]) < 0.01
    notes = rec.meta["notes"]
    assert any(n.startswith("no motor commands in this log: pwm columns rebuilt from controller.cmd_thrust") for n in notes)
    assert "no attitude in this log: mocap_roll/pitch/yaw are absent" in notes
    assert "log_controller_cmd_thrust" in rec


@real
def test_misfiled_controller_log_is_read_by_its_content():
    # the dataset's motor_data/cut_propeller_M3_2mm/E9_log00 holds the controller layout
    rec = read_recording(MISFILED, vehicle=CF)
    assert rec.meta["pwm_source"] == "mixer request (motor.mK)"
    # and without a vehicle file that declares the firmware's mixer, the pwm columns stay blank, and say so
    bare = read_recording(MISFILED)
    assert "no motor commands in this log: pwm columns are blank" in bare.meta["notes"]
    assert np.all(np.isnan(bare["pwm1"]))


@real
def test_usdlog_needs_the_vehicle_mapping(tmp_path):
    with pytest.raises(ReaderError, match="--vehicle"):
        read_recording(MOTOR)
    text = CF.read_text().replace(", log_name: m3}", "}")
    (tmp_path / "cf_nolog.yaml").write_text(text)
    with pytest.raises(ReaderError, match=r"vehicle file cf_nolog.yaml: rotors.2.log_name missing: cannot tell "
                                          r"which log column drives rotor 3"):
        read_recording(MOTOR, vehicle=tmp_path / "cf_nolog.yaml")


@real
def test_usdlog_rotor_order_follows_the_vehicle_file(tmp_path):
    text = CF.read_text().replace("log_name: m1}", "log_name: mX}").replace("log_name: m2}", "log_name: m1}")
    text = text.replace("log_name: mX}", "log_name: m2}")
    (tmp_path / "swapped.yaml").write_text(text)
    a, b = read_recording(MOTOR, vehicle=CF), read_recording(MOTOR, vehicle=tmp_path / "swapped.yaml")
    np.testing.assert_array_equal(a["pwm1"], b["pwm2"])
    np.testing.assert_array_equal(a["pwm3"], b["pwm3"])


@real
def test_usdlog_cut_short_reads_what_was_written(tmp_path):
    data = MOTOR.read_bytes()
    cut = tmp_path / "cut"
    cut.write_bytes(data[:200_000 + 17])                   # ends inside a record, no CRC
    rec = read_recording(cut, vehicle=CF)
    assert len(rec) == (200_000 + 17 - 397) // 88
    assert any("no valid CRC" in n for n in rec.meta["notes"])


# --------------------------------------------------------------------------- NanoBench
@real
def test_nanobench_cut_short_reads_the_rows_before_the_cut(tmp_path):
    raw = NANO.read_bytes()
    (tmp_path / "cut.csv.gz").write_bytes(raw[: len(raw) // 2])
    rec = read_recording(tmp_path / "cut.csv.gz", vehicle=CF)
    assert 1000 < len(rec) < 2728
    assert "the gzip stream is cut short: the rows before the cut are read" in rec.meta["notes"]


@real
def test_nanobench_values_units_and_notes():
    rec = read_recording(NANO, vehicle=CF)
    assert rec.meta["source_format"] == "nanobench_csv"
    assert len(rec) == 2728                                # zcat | wc -l = 2729 with the header
    assert rec.meta["start_time_unix_s"] == "1772422003.762882"
    assert rec.meta["firmware_version"] == "2025.12.1"     # from B2_circle_slow_rep1_metadata.yaml
    # first data row: px 0.017374, imu_acc_z 0.999287066 g, pwr_pm_vbat 3.964875550
    assert rec["mocap_x"][0] == pytest.approx(0.017374)
    assert rec["acc_z"][0] == pytest.approx(0.999287066 * 9.80665)
    assert rec["battery_v"][0] == pytest.approx(3.964875550)
    # the dataset's Vicon roll/pitch/yaw (radians, ZYX) equal ours from the quaternion: -0.003984, 0.009684
    assert rec["mocap_roll"][0] == pytest.approx(-0.003984, abs=1e-5)
    assert rec["mocap_pitch"][0] == pytest.approx(0.009684, abs=1e-5)
    pwm = np.column_stack([rec[f"pwm{i}"] for i in range(1, 5)])
    assert pwm.min() >= 0 and pwm.max() <= 65535
    # the gyro is rad/s: in flight it follows the Vicon body rate at about unit scale (deg/s: 57)
    fly = rec["mocap_z"] > 0.3
    assert 0.3 < np.std(rec["gyro_y"][fly]) / np.std(rec["vicon_wy"][fly]) < 2.0
    assert np.corrcoef(rec["gyro_y"][fly], rec["vicon_wy"][fly])[0, 1] > 0.6
    # the EKF's pitch, negated to nose-down positive, now agrees in sign with Vicon's
    assert np.corrcoef(rec["est_pitch"][fly], rec["mocap_pitch"][fly])[0, 1] > 0.8
    notes = " | ".join(rec.meta["notes"])
    assert "imu_gyro read as rad/s" in notes and "motor 86 Hz" in notes and "interpolated" in notes


# --------------------------------------------------------------------------- ours, Parquet, .mat
def _sample(n=50):
    t = np.arange(n) * 0.005
    cols = {"t": t, **{f"pwm{i}": 0.07 + 0.001 * i + 0 * t for i in range(1, 5)},
            "mocap_x": np.where(t > 0.1, np.nan, t), "gyro_z": np.sin(t)}
    return Recording(cols, {"vehicle": "qball_x4", "source": "sim"})


def test_round_trip_ours_parquet_ours(tmp_path):
    rec = _sample()
    write_recording(tmp_path / "a.csv", rec)
    first = read_recording(tmp_path / "a.csv")
    write_parquet(tmp_path / "b.parquet", Recording(first.columns, {**first.meta, "notes": ["a note"]}))
    mid = read_recording(tmp_path / "b.parquet")
    assert mid.meta["source_format"] == "parquet" and mid.meta["notes"] == ["a note"]
    write_recording(tmp_path / "c.csv", Recording(mid.columns, {"vehicle": mid.meta["vehicle"]}))
    back = read_recording(tmp_path / "c.csv")
    for k, v in rec.columns.items():
        np.testing.assert_array_equal(back[k], v)


def _make_ulog(path: Path):
    """A minimal ULog (docs.px4.io "ULog File Format"): header, flag bits, formats, subscriptions, data."""
    def msg(kind: bytes, payload: bytes) -> bytes:
        return struct.pack("<HB", len(payload), kind[0]) + payload

    formats = {
        "actuator_motors": ("uint64_t timestamp;float[4] control;", 1),
        "sensor_combined": ("uint64_t timestamp;float[3] gyro_rad;float[3] accelerometer_m_s2;", 2),
        "vehicle_local_position": ("uint64_t timestamp;float x;float y;float z;", 3),
        "vehicle_attitude": ("uint64_t timestamp;float[4] q;", 4),
        "battery_status": ("uint64_t timestamp;float voltage_v;", 5),
    }
    out = b"ULog\x01\x12\x35" + b"\x01" + struct.pack("<Q", 1_000_000)
    out += msg(b"B", bytes(16) + struct.pack("<3Q", 0, 0, 0))
    for name, (fields, _) in formats.items():
        out += msg(b"F", f"{name}:{fields}".encode())
    for name, (_, mid) in formats.items():
        out += msg(b"A", struct.pack("<BH", 0, mid) + name.encode())
    c5, s5 = np.cos(np.radians(5)), np.sin(np.radians(5))
    q_yaw90 = (np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4))   # NED: nose East
    for k in range(10):                                     # 100 Hz motors, 200 Hz IMU, 50 Hz position
        ts = 2_000_000 + 10_000 * k
        out += msg(b"D", struct.pack("<HQ4f", 1, ts, 0.1, 0.2, 0.3, 0.4 + 0.01 * k))
        for j in range(2):
            out += msg(b"D", struct.pack("<HQ6f", 2, ts + 5000 * j, 0.1, 0.2, 0.3, 0.0, 0.0, -9.81))
        if k % 2 == 0:
            out += msg(b"D", struct.pack("<HQ3f", 3, ts, 1.0, 2.0, -3.0))
        q = q_yaw90 if k < 5 else (c5, 0.0, s5, 0.0)        # then 10 deg nose up
        out += msg(b"D", struct.pack("<HQ4f", 4, ts, *q))
        out += msg(b"D", struct.pack("<HQf", 5, ts, 15.8))
    path.write_bytes(out)


def _px4_vehicle(tmp_path) -> Path:
    text = CF.read_text()
    for k in range(1, 5):
        text = text.replace(f"log_name: m{k}}}", f"log_name: motor{k}}}")
    p = tmp_path / "px4quad.yaml"
    p.write_text(text)
    return p


def test_px4_ulog_frames_and_held_streams(tmp_path):
    pytest.importorskip("pyulog")
    f = tmp_path / "flight.bin"                              # not .ulg: found by its magic bytes
    _make_ulog(f)
    assert detect_format(f) == "px4_ulog"
    rec = read_recording(f, vehicle=_px4_vehicle(tmp_path))
    assert len(rec) == 10 and rec["t"][1] == pytest.approx(0.01)
    np.testing.assert_allclose(rec["pwm4"], 0.4 + 0.01 * np.arange(10), rtol=1e-6)
    # NED (1, 2, -3) is 1 m North, 2 m East, 3 m up: W (1, -2, 3); FRD gyro (0.1, 0.2, 0.3) -> FLU (0.1, -0.2, -0.3)
    np.testing.assert_allclose([rec["mocap_x"][0], rec["mocap_y"][0], rec["mocap_z"][0]], [1, -2, 3], rtol=1e-6)
    np.testing.assert_allclose([rec["gyro_x"][0], rec["gyro_y"][0], rec["gyro_z"][0]], [0.1, -0.2, -0.3], rtol=1e-6)
    assert rec["acc_z"][0] == pytest.approx(9.81)          # specific force at rest points up
    # nose East is yaw -90 deg in North-West-Up; PX4's 10 deg nose up is pitch -10 deg (nose down positive)
    assert rec["mocap_yaw"][0] == pytest.approx(-np.pi / 2, abs=1e-6)
    assert rec["mocap_pitch"][9] == pytest.approx(-np.radians(10), abs=1e-6)
    assert rec["battery_v"][0] == pytest.approx(15.8)
    np.testing.assert_array_equal(rec["position_fresh"], [1, 0] * 5)
    assert any("position: vehicle_local_position at 50 Hz held" in n for n in rec.meta["notes"])


def test_px4_ulog_log_names_must_be_px4_motors(tmp_path):
    pytest.importorskip("pyulog")
    _make_ulog(tmp_path / "f.ulg")
    with pytest.raises(ReaderError, match=r"rotors.0.log_name 'm1': a PX4 log names a motor 'motorN'"):
        read_recording(tmp_path / "f.ulg", vehicle=CF)


# --------------------------------------------------------------------------- detection
def test_detection_from_content_not_name(tmp_path):
    rec = _sample()
    write_recording(tmp_path / "r.csv.gz", rec)
    shutil.copyfile(tmp_path / "r.csv.gz", tmp_path / "looks_plain.csv")       # gzip bytes, .csv name
    write_parquet(tmp_path / "p.csv", rec)                                     # Parquet named .csv
    write_recording(tmp_path / "text.parquet", rec)                            # CSV named .parquet
    d = np.zeros((50, 30))
    d[0] = np.arange(30) * 0.005
    scipy.io.savemat(tmp_path / "m.mat", {"qball_data": d})
    shutil.copyfile(tmp_path / "m.mat", tmp_path / "m.dat")
    assert detect_format(tmp_path / "looks_plain.csv") == "ours"
    assert detect_format(tmp_path / "p.csv") == "parquet"
    assert detect_format(tmp_path / "text.parquet") == "ours"
    assert detect_format(tmp_path / "m.dat") == "thesis_mat"
    for name in ("looks_plain.csv", "p.csv", "text.parquet"):
        np.testing.assert_array_equal(read_recording(tmp_path / name)["gyro_z"], rec["gyro_z"])
    # --format forces a reader: our CSV forced through the NanoBench reader is refused by it
    with pytest.raises(ReaderError, match="not a NanoBench CSV"):
        read_recording(tmp_path / "text.parquet", format="nanobench_csv")


@real
def test_detection_of_real_files_with_misleading_names(tmp_path):
    shutil.copyfile(MOTOR, tmp_path / "flight.csv")
    shutil.copyfile(NANO, tmp_path / "flight.parquet")
    assert detect_format(tmp_path / "flight.csv") == "crazyflie_usdlog"
    assert detect_format(tmp_path / "flight.parquet") == "nanobench_csv"
    assert detect_format(NANO) == "nanobench_csv" and detect_format(CTRL) == "crazyflie_usdlog"


# --------------------------------------------------------------------------- bad files
def _bad_files(tmp_path) -> dict[str, Path]:
    rng = np.random.default_rng(12)
    files = {}
    def put(name, data):
        files[name] = tmp_path / name
        files[name].write_bytes(data)
    put("empty.csv", b"")
    put("noise.bin", rng.integers(0, 256, 5000, dtype=np.uint8).tobytes())
    # a usdlog header that declares 9 events and then stops
    put("usd_header_cut", bytes([0xBC, 2, 0, 9, 0, 0xFF, 0xFF]) + b"fixedFreq")
    # a usdlog header whose variable lacks its type
    put("usd_bad_var", bytes([0xBC, 2, 0, 1, 0, 1, 0]) + b"ev\0" + struct.pack("<H", 1) + b"motor.m1\0")
    buf = gzip.compress(b"t,px,py,pz,qx,qy,qz,qw,motor_motor_m1\n" + b"1,2,3,4,5,6,7,8,9\n" * 5000)
    put("nano_cut.csv.gz", buf[:20])                                        # inside the header line
    put("ours_bad.csv", b"t,pwm1,pwm2,pwm3,pwm4\n0,1,1,1,1\n0.1,x,1,1,1\n")
    put("parquet_cut.parquet", b"PAR1" + rng.integers(0, 256, 300, dtype=np.uint8).tobytes())
    put("ulog_cut.ulg", b"ULog\x01\x12\x35\x01" + struct.pack("<Q", 0) + b"\x05\x00F")
    put("mat_garbage.mat", b"MATLAB 5.0 MAT-file" + bytes(200))
    put("other.csv", b"a,b,c\n1,2,3\n")
    return files


def test_bad_files_give_one_clear_error(tmp_path):
    px4 = _px4_vehicle(tmp_path)
    for name, path in _bad_files(tmp_path).items():
        start = time.process_time()     # CPU of this process: bounded work, whatever else loads the machine
        with pytest.raises(ReaderError) as err:
            read_recording(path, vehicle={"ulog": px4, "mat_": None}.get(name[:4], CF))
        msg = str(err.value)
        assert str(path) in msg and "\n" not in msg, (name, msg)
        assert time.process_time() - start < 5, name


def test_convert_cli_writes_a_recording_and_refuses_bad_input(tmp_path, capsys):
    from backend.cli import main     # in this process: what is judged is the exit code and the printed lines

    write_recording(tmp_path / "in.csv.gz", _sample())
    assert main(["convert", str(tmp_path / "in.csv.gz"), "--out", str(tmp_path / "out.csv")]) == 0
    ok = capsys.readouterr()
    assert len(ok.out.strip().splitlines()) == 1 and "ours, 50 rows" in ok.out, ok
    assert len(read_recording(tmp_path / "out.csv")) == 50
    bad = _bad_files(tmp_path)["usd_header_cut"]
    assert main(["convert", str(bad), "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert len(err.strip().splitlines()) == 1 and str(bad) in err


@real
def test_convert_real_usdlog_reads_back(tmp_path):
    from backend.cli import main
    assert main(["convert", str(MOTOR), "--out", str(tmp_path / "e8.csv"), "--vehicle", str(CF)]) == 0
    back = read_recording(tmp_path / "e8.csv")
    assert len(back) == 2604 and back.meta["vehicle"] == "crazyflie21"
    assert "no pitch in this log" in back.meta["notes"]
    np.testing.assert_array_equal(back["pwm3"], read_recording(MOTOR, vehicle=CF)["pwm3"])


@real
def test_a_crazyflie_log_without_vehicle_is_read_as_the_crazyflie_and_says_so(tmp_path, capsys):
    """No --vehicle: the format names its vehicle (crazyflie21.yaml), and the command says it took it."""
    from backend.cli import main
    assert main(["convert", str(MOTOR), "--out", str(tmp_path / "m.csv")]) == 0
    assert "no --vehicle given, using configs/vehicle/crazyflie21.yaml" in capsys.readouterr().err
    assert np.nanmax(read_recording(tmp_path / "m.csv")["pwm1"]) > 30000
    # a diagnosis of the same log: no motion data to fit, and the one line says what it can still do
    assert main(["diagnose", str(MOTOR), "--json", str(tmp_path / "d.json")]) == 2
    err = capsys.readouterr().err
    assert "using configs/vehicle/crazyflie21.yaml" in err and "add --baseline GOOD" in err.splitlines()[-1]
    good = sorted((MOTOR.parent).glob("E8_log0*"))
    assert main(["diagnose", str(MOTOR), "--baseline", *map(str, good[1:]), "--json", str(tmp_path / "t.json")]) == 0
    out = json.loads((tmp_path / "t.json").read_text())
    assert out["vehicle_file"].endswith("crazyflie21.yaml") and out["hover_trim"]["channels"][3] == "weight"
