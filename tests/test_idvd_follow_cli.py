"""`qball sim` on IDVD missions end to end: plan, fly with each follower, metrics, recording, figures."""
import json
import math

import pytest

from backend.cli import main
from sim.flight import LOG_COLUMNS
from sim.readers import read_recording

pytestmark = pytest.mark.slow       # planned flights flown end to end

METRIC_KEYS = ("tracking_rms_m", "min_clearance_m", "arrival_time_s", "max_tilt_deg", "replans")
FIGURES = ("ground_track", "position_time", "height", "attitude", "view_3d")


def test_so3_follower_flies_the_thesis_mission(tmp_path, capsys):
    """Issue targets: tracking RMS <= 5 cm with nominal sensor noise, clear of the obstacle, on time (0.5 s)."""
    out = tmp_path / "so3"
    assert main(["sim", "idvd_obstacle", "--follower", "so3", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    for k in METRIC_KEYS:
        assert k in m, k
    assert m["follower"] == "so3"
    assert m["tracking_rms_m"] <= 0.05
    assert m["min_clearance_m"] >= 0.0
    assert abs(m["arrival_time_s"] - m["desired_time_s"]) <= 0.5
    assert m["max_tilt_deg"] <= 5.0
    assert m["aborted"] is None
    for name in FIGURES:
        assert (out / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rec = read_recording(out / "recording.csv")
    assert rec.names == list(LOG_COLUMNS)
    assert rec["guidance"].max() == 1.0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["tracking_rms_m"] == m["tracking_rms_m"]


def test_pid_follower_flies_around_the_obstacle(tmp_path):
    from sim.planning.fly import run_idvd_scenario

    m = run_idvd_scenario("idvd_obstacle", tmp_path, follower="pid", figures=False)
    assert m["follower"] == "pid"
    assert m["min_clearance_m"] >= 0.0          # did not hit the obstacle (measured RMS about 5 mm)
    assert m["tracking_rms_m"] <= 0.05
    assert abs(m["arrival_time_s"] - 30.0) <= 0.5


def test_exchange_flies_two_vehicles_apart(tmp_path):
    from sim.planning.fly import run_idvd_scenario

    m = run_idvd_scenario("idvd_exchange", tmp_path, follower="so3", figures=False, seed=5)
    assert set(m["vehicles"]) == {"qball_a", "qball_b"}
    assert m["min_separation_m"] >= m["required_separation_m"]
    for v in m["vehicles"].values():
        assert v["min_clearance_m"] >= 0.0 and v["tracking_rms_m"] <= 0.05
        assert not math.isnan(v["arrival_time_s"])
    assert (tmp_path / "recording.csv").exists() and (tmp_path / "recording_qball_b.csv").exists()
    assert m["recordings"] == {"qball_a": "recording.csv", "qball_b": "recording_qball_b.csv"}


def test_unknown_follower_is_rejected(tmp_path):
    from sim.config import ConfigError
    from sim.planning.fly import run_idvd_scenario

    with pytest.raises(ConfigError):
        run_idvd_scenario("idvd_obstacle", tmp_path, follower="lqr", figures=False)
