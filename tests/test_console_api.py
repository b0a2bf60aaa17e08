"""The console's endpoints: gains with units and bounds, mission overview, recording plots and files,
plans in and out, per-job diagnosis with the uploads' names, /docs without internet."""
import json
import os
import time

import numpy as np
import pytest

from server_fixtures import auth, client_for, make_state, wait_for
from sim.recording import Recording, write_recording


@pytest.fixture
def app(tmp_path):
    s = make_state(tmp_path, start=False)
    with client_for(s) as c:
        yield s, c


def flight(n=600):
    t = np.arange(n) * 0.005
    return Recording({"t": t, **{f"pwm{i}": 0.07 + 0 * t for i in range(1, 5)}, "mocap_x": 0.1 * t, "mocap_y": 0 * t,
                      "mocap_z": 0.5 + 0 * t, "mocap_roll": 0 * t, "mocap_pitch": 0 * t, "mocap_yaw": 0 * t,
                      "battery_v": 12.5 - t * 0.01}, {"mission": "hover", "source": "sim"})


def test_gains_meta_covers_every_field_with_units_and_the_schema_bounds(app):
    s, c = app
    meta = c.get("/api/gains/meta").json()
    gains = s.session.gains.model_dump()
    paths = {f["path"]: f for f in meta["fields"]}

    def leaves(d, p=""):
        for k, v in d.items():
            q = f"{p}.{k}" if p else k
            yield from leaves(v, q) if isinstance(v, dict) else [(q, v)]
    for path, value in leaves(gains):
        f = paths[path]
        if f["kind"] in ("number", "int"):
            assert f["unit"], path
            lo, hi = f["slider"]
            assert lo <= value <= hi, (path, value, f["slider"])    # the value in force is on its slider
    assert paths["limits.vlimit"]["min"] == 0 and paths["limits.vlimit"]["min_exclusive"] and paths["limits.vlimit"]["max"] == 5.0
    assert paths["limits.tlimit"]["unit"] == "rad" and paths["controller"]["enum"] == ["quanser", "pid"]
    keys = {g["key"] for g in meta["groups"]}
    assert {"limits", "position", "height", "heading", "inner_lqr"} <= keys


def test_console_config_battery_thresholds(app):
    s, c = app
    b = c.get("/api/console/config").json()["battery"]
    assert b["empty_v"] < b["critical_v"] < b["warn_v"] < b["full_v"]
    assert b["full_v"] == s.sim.battery.v_full_v


def test_mission_overview_after_arm(app):
    s, c = app
    assert c.get("/api/mission/overview").json()["mission"] is None
    lease = c.post("/api/control/acquire", json={"operator": "t"}, headers=auth()).json()["lease"]
    assert c.post("/api/vehicle/arm", json={"mission": "scenario1"}, headers=auth(lease)).status_code == 200
    ov = c.get("/api/mission/overview").json()
    assert ov["mission"] == "scenario1" and ov["kind"] == "waypoints" and ov["plan"] is None
    assert [(w["x_m"], w["y_m"]) for w in ov["waypoints"]] == [(0.0, 0.0), (-1.0, 0.0), (-1.0, -1.0)]


def test_recordings_plot_download_and_mcap_also_once_archived(app):
    from backend.compression import compress_finished

    s, c = app
    write_recording(s.recordings_dir / "20240101-000000_hover.csv", flight())
    # heavy requests need the operator token (issue 21: unauthenticated plots starved Land)
    for heavy in ("", "/plot", "/mcap"):
        assert c.get(f"/api/recordings/20240101-000000_hover.csv{heavy}").status_code == 401
    r = c.get("/api/recordings/20240101-000000_hover.csv/plot", params={"points": 100}, headers=auth())
    assert r.status_code == 200
    d = r.json()
    assert len(d["series"]["t"]) == 100 and d["summary"]["samples"] == 600 and d["meta"]["mission"] == "hover"
    assert d["summary"]["battery_start_v"] == 12.5
    past = time.time() - 3600
    os.utime(s.recordings_dir / "20240101-000000_hover.csv", (past, past))
    assert compress_finished(s.recordings_dir)
    listed = c.get("/api/recordings").json()
    assert [(x["name"], x["compressed"]) for x in listed] == [("20240101-000000_hover.csv.gz", True)]
    # the name the arm response gave (.csv) still downloads, plots and exports
    r = c.get("/api/recordings/20240101-000000_hover.csv", headers=auth())
    assert r.status_code == 200 and r.content[:2] == b"\x1f\x8b"
    assert c.get("/api/recordings/20240101-000000_hover.csv/plot", headers=auth()).status_code == 200
    m = c.get("/api/recordings/20240101-000000_hover.csv.gz/mcap", headers=auth())
    assert m.status_code == 200 and m.content[:8] == b"\x89MCAP0\r\n"
    assert 'filename="20240101-000000_hover.mcap"' in m.headers["content-disposition"]
    assert c.get("/api/recordings/nosuch.csv/plot", headers=auth()).status_code == 404
    assert c.get("/api/recordings/..%2Fx.csv/mcap", headers=auth()).status_code == 404
    (s.recordings_dir / "bad.csv").write_text("t,pwm1\n0,1\n")
    r = c.get("/api/recordings/bad.csv/plot", headers=auth())
    assert r.status_code == 422 and "missing required column" in r.json()["detail"] and str(s.recordings_dir) not in r.text


def test_plan_export_and_import_over_rest(app):
    s, c = app
    r = c.get("/api/missions/scenario1/plan", params={"frame": "enu"})
    assert r.status_code == 200 and 'filename="scenario1.plan"' in r.headers["content-disposition"]
    plan = r.json()
    assert plan["fileType"] == "Plan" and plan["mission"]["items"][2]["params"][4:7] == [0.0, -1.0, 0.5]
    body = json.dumps(plan)
    assert c.post("/api/missions/import-plan", params={"name": "from_qgc"}, content=body).status_code == 401
    r = c.post("/api/missions/import-plan", params={"name": "from_qgc"}, content=body, headers=auth())
    assert r.status_code == 201 and r.json() == {"stored": "from_qgc", "kind": "waypoints", "label": "3 waypoints", "waypoints": 3,
                                                 "land_at_end": None, "dropped": []}
    # a camera command is dropped and named; a built-in name is not overwritten
    cam = json.loads(body)
    cam["mission"]["items"].insert(2, {"type": "SimpleItem", "command": 206, "frame": 2, "params": [1, 0, 0, 0, 0, 0, 0]})
    r = c.post("/api/missions/import-plan", params={"name": "with_cam"}, content=json.dumps(cam), headers=auth())
    assert r.status_code == 201 and len(r.json()["dropped"]) == 1
    assert "mission.items[2]" in r.json()["dropped"][0] and "DO_SET_CAM_TRIGG_DIST" in r.json()["dropped"][0]
    assert c.post("/api/missions/import-plan", params={"name": "scenario1"}, content=body,
                  headers=auth()).status_code == 409
    assert c.get("/api/missions/from_qgc").json()["waypoints"][2]["y_m"] == -1.0
    plan["mission"]["items"][3]["frame"] = 0
    r = c.post("/api/missions/import-plan", params={"name": "g"}, content=json.dumps(plan), headers=auth())
    assert r.status_code == 422 and "mission.items[3].frame" in r.json()["detail"][0]["msg"]
    # the lab's rules still apply: a waypoint outside the flyable zone is refused, naming it
    plan["mission"]["items"][3]["frame"] = 4
    plan["mission"]["items"][3]["params"][4] = 9.0      # ENU x East 9 m: W y = -9 m
    r = c.post("/api/missions/import-plan", params={"name": "far"}, content=json.dumps(plan), headers=auth())
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["waypoints", 2, "y_m"]
    assert c.get("/api/missions/idvd_obstacle/plan").status_code == 422
    assert c.get("/api/missions/nosuch/plan").status_code == 404


def test_diagnosis_jobs_keep_their_names_and_status(app, tmp_path):
    s, c = app
    r = c.post("/api/diagnose", params={"filename": "C:\\flights\\lab run 3.csv"}, content=b"t,pwm1\n0,0.05\n",
               headers={**auth(), "Content-Type": "text/csv"})
    assert r.status_code == 202 and r.json()["recording"] == "lab run 3.csv"
    job1 = r.json()["job"]
    r = c.post("/api/diagnose", params={"filename": "../../etc/passwd"}, content=b"garbage",
               headers={**auth(), "Content-Type": "text/csv"})
    job2 = r.json()["job"]
    assert r.json()["recording"] == "passwd"
    st = wait_for(lambda: (x := c.get(f"/api/diagnose/{job1}").json())["status"] == "failed" and x, timeout=60)
    assert st["source"] == "upload" and "lab run 3.csv" in st["error"] and "upload-" not in st["error"]
    wait_for(lambda: c.get(f"/api/diagnose/{job2}").json()["status"] == "failed", timeout=60)
    jobs = c.get("/api/diagnose").json()
    assert [j["job"] for j in jobs] == [job1, job2] and all(j["status"] == "failed" for j in jobs)


def test_docs_render_from_local_assets(app):
    _, c = app
    for page in ("/docs", "/redoc"):
        html = c.get(page).text
        assert "cdn." not in html and "googleapis" not in html and "/static-docs/" in html
    for asset in ("swagger-ui-bundle.js", "swagger-ui.css", "redoc.standalone.js"):
        assert c.get(f"/static-docs/{asset}").status_code == 200
