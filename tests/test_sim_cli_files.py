"""`qball sim --out NAME.csv` writes the recording as that plain CSV file (recording.md), `.csv.gz` gzip;
the metrics beside it; a folder keeps the folder layout."""
import gzip
import json

import numpy as np
import pytest

from backend.cli import main
from sim.readers import read_recording

GZIP_MAGIC = b"\x1f\x8b"


def test_a_csv_name_gets_a_plain_csv_recording_and_gz_a_gzip_one(tmp_path, capsys):
    out = tmp_path / "flights" / "hover.csv"
    assert main(["sim", "hover", "--duration", "1", "--out", str(out)]) == 0
    said = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert said["recording"] == str(out) and out.is_file()
    raw = out.read_bytes()
    assert raw[:2] != GZIP_MAGIC and raw.startswith(b"# vehicle: ")
    lines = raw.decode("ascii").splitlines()
    header = next(ln for ln in lines if not ln.startswith("#"))
    assert header.split(",")[0] == "t" and all(len(ln.split(",")) == len(header.split(","))
                                                 for ln in lines[lines.index(header):])
    plain = read_recording(out)
    assert plain["t"][-1] == pytest.approx(1.0, abs=0.01)
    assert json.loads((tmp_path / "flights" / "hover.metrics.json").read_text())
    assert sorted(p.name for p in (tmp_path / "flights").iterdir()) == ["hover.csv", "hover.metrics.json"]

    gz = tmp_path / "flights" / "hover2.csv.gz"
    assert main(["sim", "hover", "--duration", "1", "--out", str(gz)]) == 0
    assert gz.read_bytes()[:2] == GZIP_MAGIC
    assert gzip.decompress(gz.read_bytes()).startswith(b"# vehicle: ")
    np.testing.assert_array_equal(read_recording(gz)["true_z"], plain["true_z"])     # same seed, same flight


def test_a_folder_keeps_the_folder_layout_and_an_existing_folder_named_csv_is_refused(tmp_path, capsys):
    assert main(["sim", "hover", "--duration", "1", "--out", str(tmp_path / "run"), "--no-figures"]) == 0
    assert (tmp_path / "run" / "recording.csv").is_file() and (tmp_path / "run" / "metrics.json").is_file()
    (tmp_path / "old.csv").mkdir()
    assert main(["sim", "hover", "--duration", "1", "--out", str(tmp_path / "old.csv")]) == 2
    assert "is a folder" in capsys.readouterr().err
