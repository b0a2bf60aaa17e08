"""Readers by discovery, one door (sim/readers): every format is a module declaring READER, found by import.

`tests/data/readers_before.json` holds what the readers gave before the registry (commit 5628978: our CSV
and .mat through the old `sim.recording.read_recording`, the rest through `read_any`), for every shared
real flight (read with the Crazyflie's vehicle file) and four seeded fixtures: rows, column names in order
and a SHA-256 of each column's float64 values.  The one door must give exactly the same.
"""
import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import scipy.io

import sim.readers as R
from sim.readers import FORMATS, Reader, ReaderError, detect_format, read_recording
from sim.readers.common import Notes, build
from sim.readers.parquet import write_parquet
from sim.recording import Recording, write_recording

REPO = Path(__file__).resolve().parents[1]
REAL = (REPO.parent / "shared" / "data" / "real").resolve()
CF = str(REPO / "configs" / "vehicle" / "crazyflie21.yaml")
BEFORE = json.loads((REPO / "tests" / "data" / "readers_before.json").read_text())


def _fixtures(tmp: Path) -> dict[str, Path]:
    t = np.arange(200) * 0.005
    rng = np.random.default_rng(7)
    cols = {"t": t, **{f"pwm{i}": 0.07 + 0.001 * rng.standard_normal(200) for i in range(1, 5)},
            "gyro_z": rng.standard_normal(200), "mocap_x": np.where(t > 0.5, np.nan, t)}
    rec = Recording(cols, {"vehicle": "qball_x4", "source": "sim", "rate_hz": "200"})
    write_recording(tmp / "r.csv", rec)
    write_recording(tmp / "r.csv.gz", rec)
    write_parquet(tmp / "r.parquet", rec)
    d = np.zeros((60, 400))
    d[0] = np.arange(400) * 0.005
    d[5:55] = np.linspace(0, 1, 400) * np.arange(1, 51)[:, None] * 1e-3
    scipy.io.savemat(tmp / "m.mat", {"qball_data": d})
    return {f"fixture/{n}": tmp / n for n in ("r.csv", "r.csv.gz", "r.parquet", "m.mat")}


def _fingerprint(rec: Recording) -> dict:
    return {"rows": len(rec), "columns": list(rec.columns),
            "sha256": {k: hashlib.sha256(np.ascontiguousarray(np.asarray(v, np.float64)).tobytes()).hexdigest()
                       for k, v in rec.columns.items()}}


def test_fixtures_read_exactly_as_before(tmp_path):
    for name, path in _fixtures(tmp_path).items():
        assert _fingerprint(read_recording(path)) == BEFORE[name], name


@pytest.mark.skipif(not REAL.is_dir(), reason="shared real flights not found")
@pytest.mark.parametrize("name", sorted(k for k in BEFORE if not k.startswith("fixture/")))
def test_each_shared_real_file_reads_exactly_as_before(name):
    assert _fingerprint(read_recording(REAL / name, vehicle=CF)) == BEFORE[name]


def test_every_reader_module_is_discovered_with_its_declaration():
    assert set(FORMATS) == {"ours", "parquet", "thesis_mat", "crazyflie_usdlog", "nanobench_csv", "px4_ulog"}
    order = [r.priority for r in FORMATS.values()]
    assert order == sorted(order)                                   # sniffed in priority order
    assert FORMATS["ours"].suffixes == (".csv", ".csv.gz") and FORMATS["ours"].limits
    assert FORMATS["nanobench_csv"].vehicle == FORMATS["crazyflie_usdlog"].vehicle == "crazyflie21.yaml"
    assert FORMATS["nanobench_csv"].priority < FORMATS["ours"].priority       # the more specific CSV first
    # a module of the package that declares no READER is refused, not skipped
    with pytest.raises(ImportError, match="declares no READER"):
        R.discover("sim.diagnosis", [str(REPO / "sim" / "diagnosis")])


@pytest.fixture
def tsv_reader():
    """A reader defined only here: tab-separated 't<TAB>m1..' text with a '#tsv' first line."""
    def read(path, vehicle=None):
        lines = [ln.split("\t") for ln in path.read_text().splitlines()[1:]]
        names, rows = lines[0], np.array(lines[1:], float)
        cols = {"t": rows[:, 0], **{f"pwm{i}": rows[:, i] for i in range(1, len(names))}}
        return build(path, "tsv_test", cols, len(names) - 1, Notes(), {"source": "tsv_test"}, vehicle)

    r = Reader("tsv_test", "a test's TSV", read, lambda head: head.raw.startswith(b"#tsv\n"), suffixes=(".tsv",),
               priority=5)
    R.register(r)
    yield r
    R.unregister("tsv_test")


def test_a_reader_defined_in_a_test_is_found_by_the_door(tmp_path, tsv_reader):
    f = tmp_path / "flight.log"                                      # not its suffix: found by content
    f.write_text("#tsv\nt\tm1\tm2\tm3\tm4\n" + "".join(f"{k * 0.01}\t0.1\t0.2\t0.3\t0.4\n" for k in range(5)))
    assert detect_format(f) == "tsv_test"
    rec = read_recording(f)
    assert len(rec) == 5 and rec["pwm3"][0] == 0.3 and rec.meta["source_format"] == "tsv_test"
    # our own CSV is still ours: the new reader claims only what its sniff says
    write_recording(tmp_path / "r.csv", Recording({"t": np.arange(3.0), **{f"pwm{i}": np.zeros(3) for i in
                                                                             range(1, 5)}}))
    assert detect_format(tmp_path / "r.csv") == "ours"


def test_wrong_suffix_right_content_still_reads(tmp_path):
    fx = _fixtures(tmp_path)
    for src, wrong in (("fixture/r.csv.gz", "a.parquet"), ("fixture/r.parquet", "b.csv"),
                       ("fixture/m.mat", "c.csv.gz"), ("fixture/r.csv", "d.csv.gz")):
        shutil.copyfile(fx[src], tmp_path / wrong)
        assert _fingerprint(read_recording(tmp_path / wrong)) == BEFORE[src], wrong


def test_unknown_and_garbled_files_name_the_formats_tried(tmp_path):
    cases = {"other.csv": b"a,b,c\n1,2,3\n", "noise.bin": bytes(np.random.default_rng(3).integers(0, 256, 4000,
                                                                                                 dtype=np.uint8)),
             "cut.csv.gz": b"\x1f\x8b\x08\x00" + bytes(30)}
    for name, data in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(ReaderError) as e:
            read_recording(tmp_path / name)
        msg = str(e.value)
        assert str(tmp_path / name) in msg and "\n" not in msg, msg
        assert "formats tried: " in msg and all(n in msg for n in FORMATS), msg
    with pytest.raises(ReaderError, match="empty file"):
        (tmp_path / "empty.csv").write_bytes(b"")
        read_recording(tmp_path / "empty.csv")
    with pytest.raises(ReaderError, match="unknown; known: "):
        read_recording(tmp_path / "other.csv", format="nope")


def test_the_budgets_hold_for_every_reader(tmp_path):
    fx = _fixtures(tmp_path)
    with pytest.raises(ReaderError, match="more than 10 rows"):
        read_recording(fx["fixture/r.parquet"], max_rows=10)           # a reader that does not stream
    with pytest.raises(ReaderError, match="more than 10 rows"):
        read_recording(fx["fixture/r.csv.gz"], max_rows=10)            # ours: enforced while it reads
    with pytest.raises(ReaderError, match="bytes"):
        read_recording(fx["fixture/m.mat"], max_bytes=100)
