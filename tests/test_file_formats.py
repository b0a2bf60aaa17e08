"""Files other tools open: QGroundControl .plan missions, MCAP for Foxglove, compressed recordings; first-run notice."""
import gzip
import json
import math
import os
import time

import numpy as np
import pytest
import yaml

from backend.cli import main
from sim.missions.qgc_plan import PlanError
from sim.missions import mission_to_plan, plan_to_mission
from sim.mission import MISSION_DIR
from sim.recording import Recording, RecordingWriter, write_recording
from sim.readers import read_recording


def waypoint_missions():
    out = []
    for f in sorted(MISSION_DIR.glob("*.yaml")):
        d = yaml.safe_load(f.read_text())
        if d.get("kind", "waypoints") == "waypoints":
            out.append(d)
    return out


def one_line_error(capsys, argv):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    return err


def wp_item(frame, x, y, z, yaw=None, hold=0, accept=0, command=16):
    return {"type": "SimpleItem", "command": command, "frame": frame, "autoContinue": True,
            "params": [hold, accept, 0, yaw, x, y, z]}


def plan_of(*items):
    return {"fileType": "Plan", "version": 1, "mission": {"items": list(items)}}


# ---------------------------------------------------------------- QGroundControl plans
@pytest.mark.parametrize("frame", [1, 4])
def test_plan_round_trip_is_exact_for_every_waypoint_mission(frame):
    for m in waypoint_missions():
        back = plan_to_mission(json.loads(json.dumps(mission_to_plan(m, frame))), m["name"])
        assert len(back["waypoints"]) == len(m["waypoints"])
        for a, b in zip(m["waypoints"], back["waypoints"]):
            for k in ("x_m", "y_m", "height_m"):
                assert b[k] == a[k], (m["name"], k)
            assert b["heading_deg"] == a.get("heading_deg", 0.0)
            assert b["wait_s"] == a.get("wait_s", 0.0)
        assert back["duration_s"] == m["duration_s"] and back["land_at_end"] == m.get("land_at_end")


def test_local_frames_map_to_w():
    # NED: x North, y East, z Down -> W x North, y West, z Up; the yaw is clockwise, our heading counter-clockwise
    d = plan_to_mission(plan_of(wp_item(1, 1.5, 0.25, -0.75, yaw=30.0, hold=4)), "n")
    assert d["waypoints"][0] == {"x_m": 1.5, "y_m": -0.25, "height_m": 0.75, "heading_deg": -30.0, "wait_s": 4.0}
    # ENU: x East, y North, z Up
    d = plan_to_mission(plan_of(wp_item(4, 0.25, 1.5, 0.75)), "e")
    assert (d["waypoints"][0]["x_m"], d["waypoints"][0]["y_m"]) == (1.5, -0.25)
    assert d["waypoints"][0]["height_m"] == 0.75
    # a blank yaw keeps the previous heading; NAV_LAND at the end lands
    d = plan_to_mission(plan_of(wp_item(1, 0, 0, -1, yaw=-90), wp_item(1, 1, 0, -1), wp_item(1, 0, 0, 0, command=21)), "l")
    assert [w["heading_deg"] for w in d["waypoints"]] == [90.0, 90.0] and d["land_at_end"]


@pytest.mark.parametrize("plan, words", [
    (plan_of(wp_item(3, 47.39, 8.54, 10)), ["items[0].frame", "3", "GLOBAL_RELATIVE_ALT", "--origin"]),
    (plan_of(wp_item(1, 0, 0, -1), wp_item(0, 47.39, 8.54, 10)), ["items[1].frame", "MAV_FRAME_GLOBAL"]),
    (plan_of(wp_item(1, 0, 0, -1), wp_item(1, 0, 0, -1, command=20)), ["items[1].command", "20", "RETURN_TO_LAUNCH", "21 NAV_LAND"]),
    (plan_of(wp_item(1, 0, 0, -1), wp_item(1, 1, 0, -1, command=22)), ["items[1].command", "22", "before the first"]),
    (plan_of(wp_item(1, 0, 0, -1, command=17), wp_item(1, 1, 0, -1)), ["items[0].command", "17", "last item"]),
    (plan_of(wp_item(1, 0, 0, -1), wp_item(1, 0, 0, -1, command=177)), ["items[1].command", "DO_JUMP", "unroll"]),
    (plan_of(wp_item(8, 0, 0, -1)), ["items[0].frame", "BODY_NED"]),
    (plan_of(wp_item(1, 0, 0, -1, accept=0.5)), ["items[0].params[1]", "acceptance radius"]),
    (plan_of(wp_item(1, 0, 0, 1.0)), ["items[0].params[6]", "not above the floor"]),
    (plan_of(wp_item(1, 0, 0, 0, command=21), wp_item(1, 0, 0, -1)), ["items[0].command", "last item"]),
    (plan_of(wp_item(1, 0, 0, -1), wp_item(1, 2, 0, 0, command=21)), ["items[1].params[4:6]", "away from the last"]),
    (plan_of(wp_item(1, "a", 0, -1)), ["items[0].params[4]", "finite number"]),
    (plan_of({"type": "ComplexItem", "complexItemType": "survey"}), ["items[0].type", "ComplexItem"]),
    ({"fileType": "Mission"}, ["fileType"]),
    (plan_of(), ["mission.items", "empty"]),
])
def test_what_does_not_map_is_refused_in_one_line(plan, words):
    with pytest.raises(PlanError) as e:
        plan_to_mission(plan, "x")
    msg = str(e.value)
    assert "\n" not in msg
    for w in words:
        assert w in msg, msg


def test_mission_cli_export_import(tmp_path, capsys):
    out = tmp_path / "s1.plan"
    assert main(["mission", "export", "scenario1", "--plan", str(out), "--frame", "enu"]) == 0
    plan = json.loads(out.read_text())
    assert plan["fileType"] == "Plan" and {i["frame"] for i in plan["mission"]["items"]} == {4}
    # scenario1 takes off over its start, flies three waypoints and ends as the station's settings say
    assert [i["command"] for i in plan["mission"]["items"]] == [22, 16, 16, 16]
    assert all(len(i["params"]) == 7 for i in plan["mission"]["items"])
    back = tmp_path / "back.yaml"
    assert main(["mission", "import", str(out), "--out", str(back), "--name", "s1_copy"]) == 0
    doc = yaml.safe_load(back.read_text())
    assert doc["name"] == "s1_copy" and [(w["x_m"], w["y_m"]) for w in doc["waypoints"]] == [(0.0, 0.0), (-1.0, 0.0), (-1.0, -1.0)]
    from sim.mission import load_waypoint_mission
    assert load_waypoint_mission(str(back)).waypoints[2].wait_s == 12.0
    assert doc["land_at_end"] is None                 # null, "land at mission end" by the station's settings
    said = capsys.readouterr().out
    assert said.count(str(out)) == 1 and said.count(str(back)) == 1 and "station's settings" in said
    # refusals: one line naming the file, the item and the field; exit 2
    bad = tmp_path / "global.plan"
    bad.write_text(json.dumps(plan_of(wp_item(3, 47.39, 8.54, 10))))
    err = one_line_error(capsys, ["mission", "import", str(bad), "--out", str(tmp_path / "x.yaml")])
    assert "global.plan" in err and "items[0].frame" in err
    (tmp_path / "broken.plan").write_text("{not json")
    assert "not JSON" in one_line_error(capsys, ["mission", "import", str(tmp_path / "broken.plan"), "--out", str(tmp_path / "y.yaml")])
    assert "no such file" in one_line_error(capsys, ["mission", "import", str(tmp_path / "nope.plan"), "--out", str(tmp_path / "z.yaml")])
    assert "idvd" in one_line_error(capsys, ["mission", "export", "idvd_obstacle", "--plan", str(tmp_path / "i.plan")])
    assert "unknown mission" in one_line_error(capsys, ["mission", "export", "nosuch", "--plan", str(tmp_path / "n.plan")])


def test_imported_plan_estimates_a_duration(tmp_path):
    d = plan_to_mission(plan_of(wp_item(1, 0, 0, -0.5, hold=5), wp_item(1, 1, 0, -0.5, hold=5)), "d")
    # 5 s + climb 0.5 m and a 1 m leg at 0.3 m/s + 10 s of holds + 10 s to settle
    assert d["duration_s"] == math.ceil(5 + 0.5 / 0.3 + 1 / 0.3 + 10 + 10)


# ---------------------------------------------------------------- MCAP
def sample_flight(n=400):
    t = np.arange(n) * 0.005
    cols = {"t": t, **{f"pwm{i}": 0.07 + 0.001 * i + 0 * t for i in range(1, 5)},
            "mocap_x": np.where((t > 0.5) & (t < 0.6), np.nan, 0.1 * t), "mocap_y": -0.2 * t, "mocap_z": 0.5 + 0 * t,
            "mocap_roll": 0 * t, "mocap_pitch": 0 * t, "mocap_yaw": 0.5 * t,
            "cmd_x": 0 * t + 1.0, "cmd_y": 0 * t, "cmd_z": 0 * t + 0.5, "battery_v": 12.6 - 0.01 * t}
    return Recording(cols, {"vehicle": "qball_x4", "source": "sim", "started": "2024-05-01T10:00:00"})


def read_mcap(path):
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        r = make_reader(f)
        msgs = {}
        for schema, channel, message in r.iter_messages():
            msgs.setdefault(channel.topic, []).append((schema, message))
        return msgs


def test_mcap_export_typed_messages(tmp_path, capsys):
    rec = sample_flight()
    write_recording(tmp_path / "f.csv.gz", rec)
    assert main(["export", str(tmp_path / "f.csv.gz"), "--mcap", str(tmp_path / "f.mcap")]) == 0
    msgs = read_mcap(tmp_path / "f.mcap")
    lost = int(np.isnan(rec["mocap_x"]).sum())
    assert len(msgs["/qball/pose"]) == len(rec) - lost and len(msgs["/tf"]) == len(rec) - lost
    assert len(msgs["/qball/pwm"]) == len(msgs["/qball/commands"]) == len(msgs["/qball/battery"]) == len(rec)
    schema, m = msgs["/qball/pose"][10]
    assert schema.name == "foxglove.PoseInFrame" and schema.encoding == "jsonschema"
    body = json.loads(m.data)
    assert body["frame_id"] == "world" and body["pose"]["position"]["x"] == rec["mocap_x"][10]
    q = body["pose"]["orientation"]     # yaw only: a rotation about z by 0.5 t
    assert q["z"] == pytest.approx(math.sin(0.25 * rec["t"][10])) and q["w"] == pytest.approx(math.cos(0.25 * rec["t"][10]))
    assert msgs["/tf"][0][0].name == "foxglove.FrameTransform"
    pwm = json.loads(msgs["/qball/pwm"][0][1].data)
    assert pwm["pwm3"] == rec["pwm3"][0] and msgs["/qball/pwm"][0][0].name == "qball.Pwm"
    # log times: the recording's start + t, strictly increasing
    times = [m.log_time for _, m in msgs["/qball/battery"]]
    assert all(b > a for a, b in zip(times, times[1:]))
    assert main(["export", str(tmp_path / "f.csv.gz"), "--mcap", str(tmp_path / "g.mcap"), "--rate", "50"]) == 0
    assert len(read_mcap(tmp_path / "g.mcap")["/qball/pwm"]) == 100     # 2 s at 50 Hz
    capsys.readouterr()
    assert "no such file" in one_line_error(capsys, ["export", str(tmp_path / "none.csv"), "--mcap", str(tmp_path / "n.mcap")])
    assert "--rate" in one_line_error(capsys, ["export", str(tmp_path / "f.csv.gz"), "--mcap", str(tmp_path / "n.mcap"), "--rate", "0"])


# ---------------------------------------------------------------- compressed recordings
def test_gzip_recording_cut_short_still_reads(tmp_path):
    f = tmp_path / "live.csv.gz"
    w = RecordingWriter(f, ["t", "pwm1", "pwm2", "pwm3", "pwm4"], flush_every=10)
    w.write_rows(np.column_stack([np.arange(25) * 0.005] + [np.full(25, 0.07)] * 4))
    # not closed (a killed server): the sync-flushed part reads back without the gzip trailer
    rec = read_recording(f)
    assert 20 <= len(rec) <= 25
    w.close()
    assert len(read_recording(f)) == 25


def test_archiver_compresses_only_finished_recordings(tmp_path):
    from backend.compression import compress_finished, list_recordings, resolve

    rec = sample_flight()
    old, active, young = (tmp_path / n for n in ("a_old.csv", "b_active.csv", "c_young.csv"))
    for p in (old, active, young):
        write_recording(p, rec)
    past = time.time() - 3600
    for p in (old, active):
        os.utime(p, (past, past))
    held = open(tmp_path / "d_open.csv", "w")         # a writer of this process still has it open
    held.write("t,pwm1,pwm2,pwm3,pwm4\n")
    held.flush()
    os.utime(tmp_path / "d_open.csv", (past, past))
    try:
        done = compress_finished(tmp_path, active={"b_active.csv"})
    finally:
        held.close()
    assert [p.name for p in done] == ["a_old.csv.gz"]
    assert not old.exists() and active.exists() and young.exists() and (tmp_path / "d_open.csv").exists()
    back = read_recording(tmp_path / "a_old.csv.gz")
    np.testing.assert_array_equal(back["mocap_x"], rec["mocap_x"])
    assert abs((tmp_path / "a_old.csv.gz").stat().st_mtime - past) < 1     # the flight's time is kept
    assert resolve(tmp_path, "a_old.csv") == tmp_path / "a_old.csv.gz"       # old names keep working
    assert resolve(tmp_path, "nosuch.csv") is None
    assert "a_old.csv.gz" in [p.name for p in list_recordings(tmp_path)]
    with gzip.open(tmp_path / "a_old.csv.gz", "rt") as f:
        assert f.readline().startswith("# vehicle: qball_x4")


# ---------------------------------------------------------------- first run
def test_compile_notice_only_when_the_cache_is_missing_or_stale(tmp_path):
    import io

    from backend import firstrun

    root = tmp_path / "sim"
    (root / "__pycache__").mkdir(parents=True)
    src = root / "flight.py"
    src.write_text("from numba import njit\n@njit(cache=True)\ndef f():\n    return 1\n")
    (root / "plain.py").write_text("x = 1\n")
    assert firstrun.modules_to_compile(root) == [src]
    idx = root / "__pycache__" / "flight.f-2.py311.nbi"
    idx.write_bytes(b"")
    assert firstrun.modules_to_compile(root) == []
    later = time.time() + 10
    os.utime(src, (later, later))                  # edited after compiling: numba compiles it again
    assert firstrun.modules_to_compile(root) == [src]
    buf = io.StringIO()
    old = firstrun.SIM
    firstrun.SIM = root
    try:
        assert firstrun.notice_if_compiling("qball sim", buf)
    finally:
        firstrun.SIM = old
    line = buf.getvalue()
    assert line.count("\n") == 1 and line.startswith("qball sim: compiling the simulator (first run only, about")
