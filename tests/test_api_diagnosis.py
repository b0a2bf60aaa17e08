"""Diagnosis over REST: upload a recording, follow the job's progress, get the diagnosis.md JSON and the report."""
import pytest

from server_fixtures import auth, client_for, make_state, wait_for


@pytest.fixture(scope="module")
def flight_csv(tmp_path_factory):
    from sim.mission import load_waypoint_mission
    from sim.scenario import fly_mission
    out = tmp_path_factory.mktemp("diag") / "hover.csv"
    fly_mission(load_waypoint_mission("hover"), seed=3, duration_s=40.0, out_csv=out)
    return out


@pytest.mark.slow
def test_upload_diagnose_and_report(tmp_path, flight_csv):
    s = make_state(tmp_path)
    try:
        with client_for(s) as c:
            r = c.post("/api/diagnose", content=flight_csv.read_bytes(), headers={"Content-Type": "text/csv", **auth()})
            assert r.status_code == 202
            job = r.json()["job"]
            seen = []
            def done():
                st = c.get(f"/api/diagnose/{job}").json()
                seen.append(st["progress"])
                return st if st["status"] in ("done", "failed") else None
            st = wait_for(done, timeout=120, period=0.2)
            assert st["status"] == "done", st["error"]
            assert {"recording", "nominal", "mismatches", "findings", "unexplained_rmse"} <= set(st["result"])
            rep = c.get(st["report"])
            assert rep.status_code == 200 and rep.text.lstrip().lower().startswith("<!doctype html")
    finally:
        s.session.stop()


@pytest.mark.slow
def test_bad_uploads_are_clear(tmp_path):
    s = make_state(tmp_path, start=False)
    with client_for(s) as c:
        assert c.post("/api/diagnose").status_code == 401
        assert c.post("/api/diagnose", headers=auth()).status_code == 422
        assert c.post("/api/diagnose", params={"recording": "nosuch.csv"}, headers=auth()).status_code == 404
        r = c.post("/api/diagnose", content=b"t,pwm1\n0,0.05\n", headers={"Content-Type": "text/csv", **auth()})
        job = r.json()["job"]
        st = wait_for(lambda: (x := c.get(f"/api/diagnose/{job}").json())["status"] in ("done", "failed") and x,
                      timeout=30)
        assert st["status"] == "failed" and "missing required column" in st["error"]
        assert c.get("/api/diagnose/nojob").status_code == 404
