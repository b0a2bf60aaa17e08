"""Recording format (recording.md): round trip, streaming, torn files, the thesis .mat importer."""
import gzip

import numpy as np
import pytest
import scipy.io

from sim.recording import Recording, RecordingError, RecordingWriter, write_recording
from sim.readers import read_recording


def sample_rec():
    t = np.arange(0, 1, 0.005)
    cols = {"t": t, **{f"pwm{i}": 0.07 + 0.001 * i + 0 * t for i in range(1, 5)},
            "mocap_x": np.where(t > 0.5, np.nan, t), "true_z": t ** 2}
    return Recording(cols, {"vehicle": "qball_x4", "source": "sim", "rate_hz": "200"})


@pytest.mark.parametrize("name", ["r.csv", "r.csv.gz"])
def test_round_trip(tmp_path, name):
    rec = sample_rec()
    write_recording(tmp_path / name, rec)
    back = read_recording(tmp_path / name)
    # the file's metadata, and what the door adds to every recording it reads (sim/readers)
    assert back.meta == {**rec.meta, "source_format": "ours", "file": name, "notes": []}
    for k, v in rec.columns.items():
        np.testing.assert_array_equal(back[k], v)     # repr() keeps every float bit, blanks are NaN


def test_blank_field_is_missing(tmp_path):
    write_recording(tmp_path / "r.csv", sample_rec())
    line = (tmp_path / "r.csv").read_text().splitlines()[-1]
    assert ",," in line or line.split(",")[5] == ""


def test_empty_fields_anywhere_on_a_line_read_as_nan(tmp_path):
    """An empty field first, last, between two others or beside another is NaN; a file without any is read
    without the blank-field pass (the reader looks for one first) and gives the same numbers."""
    f = tmp_path / "b.csv"
    f.write_text("pwm1,t,pwm2,pwm3,pwm4\n,0.0,0.2,0.3,0.4\n0.1,0.01,,0.3,0.4\n0.1,0.02,0.2,,\n0.1,0.03,0.2,0.3,\n"
                 "0.1,0.04,0.2,0.3,0.4\n")
    rec = read_recording(f)
    got = np.column_stack([rec[k] for k in ("pwm1", "t", "pwm2", "pwm3", "pwm4")])
    want = np.array([[np.nan, 0.0, 0.2, 0.3, 0.4], [0.1, 0.01, np.nan, 0.3, 0.4], [0.1, 0.02, 0.2, np.nan, np.nan],
                     [0.1, 0.03, 0.2, 0.3, np.nan], [0.1, 0.04, 0.2, 0.3, 0.4]])
    np.testing.assert_array_equal(got, want)
    g = tmp_path / "full.csv"
    g.write_text("t,pwm1,pwm2,pwm3,pwm4\n0.0,0.1,0.2,0.3,0.4\n0.01,1e-3,-2.5,7,0\n")
    np.testing.assert_array_equal(read_recording(g)["pwm2"], [0.2, -2.5])


def test_streaming_writer_survives_a_kill(tmp_path):
    f = tmp_path / "live.csv"
    w = RecordingWriter(f, ["t", "pwm1", "pwm2", "pwm3", "pwm4"], flush_every=10)
    w.write_rows(np.column_stack([np.arange(25) * 0.005] + [np.full(25, 0.07)] * 4))
    # not closed: as if the process were killed; what was flushed reads back
    rec = read_recording(f)
    assert len(rec) >= 20
    # and a torn last line is dropped rather than failing the read
    with open(f, "a") as fh:
        fh.write("0.5,0.07,0.0")
    assert len(read_recording(f)) == len(rec)
    w.close()


def test_missing_required_column(tmp_path):
    (tmp_path / "r.csv").write_text("t,pwm1\n0,0.05\n")
    with pytest.raises(RecordingError, match="missing required column"):
        read_recording(tmp_path / "r.csv")


def test_time_must_increase(tmp_path):
    (tmp_path / "r.csv").write_text("t,pwm1,pwm2,pwm3,pwm4\n0,0.05,0.05,0.05,0.05\n0,0.05,0.05,0.05,0.05\n")
    with pytest.raises(RecordingError, match="strictly increasing"):
        read_recording(tmp_path / "r.csv")


def test_unknown_columns_are_kept(tmp_path):
    (tmp_path / "r.csv").write_text("# source: other\nt,pwm1,pwm2,pwm3,pwm4,my_signal\n0,0.05,0.05,0.05,0.05,3\n")
    rec = read_recording(tmp_path / "r.csv")
    assert rec["my_signal"][0] == 3 and rec.meta["source"] == "other"


def test_thesis_mat_import(tmp_path):
    # a synthetic qball_data with the appendix B rows: Optitrack O -> W (x_W = -z_O, y_W = -x_O, z_W = y_O)
    n = 400
    d = np.zeros((51, n))
    d[0] = np.arange(n) * 0.005
    d[1:5] = 0.07
    d[25, 50:] = 0.5          # joystick throttle up at sample 50
    d[10] = -9.81
    d[10, 300] = -25.0        # touch-down impact at sample 300
    d[29], d[30], d[31] = 0.1, 0.8, -0.3     # x_O, y_O (height), z_O
    d[47] = 0.02              # Optitrack roll, logged with its sign flipped
    scipy.io.savemat(tmp_path / "flight.mat", {"qball_data": d})
    rec = read_recording(tmp_path / "flight.mat")
    assert len(rec) == 250
    assert rec["t"][0] == pytest.approx(0.25)
    assert rec["mocap_x"][0] == pytest.approx(0.3) and rec["mocap_y"][0] == pytest.approx(-0.1)
    assert rec["mocap_z"][0] == pytest.approx(0.8) and rec["mocap_roll"][0] == pytest.approx(-0.02)


def test_sim_recording_round_trip(tmp_path):
    from sim.flight import Flight, LOG_COLUMNS
    from sim.guidance.waypoints import Waypoint
    f = Flight(waypoints=[Waypoint(0, 0, 0.5)], seed=3)
    f.set_input("throttle", 0.6)
    rows = f.run(5.0)
    rec = Recording.from_array(LOG_COLUMNS, rows, {"source": "sim"})
    write_recording(tmp_path / "sim.csv.gz", rec)
    back = read_recording(tmp_path / "sim.csv.gz")
    assert set(back.names) == set(LOG_COLUMNS)
    for c in ("true_x", "true_z", "pwm1", "mocap_x"):
        np.testing.assert_array_equal(back[c], rec[c])
