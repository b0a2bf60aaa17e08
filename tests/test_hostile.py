"""Issue 14: hostile and faulty input.  The station answers each case with a 4xx naming the field and the
reason, stores nothing from it, and keeps flying; state changes are atomic; storage faults are honest
and clear themselves."""
import errno
import threading

import pytest

from hostile_cases import CASES, MISSION, detail_text, gzip_bomb
from server_fixtures import auth, client_for, control, make_state, wait_for

WORDS = {   # what the refusal must say (field and reason)
    "yaml_alias_bomb": ["line", "aliases"], "yaml_deep": ["line", "nested deeper"],
    "json_deep_mission": ["nested", "at most 32"], "json_deep_params": ["nested", "at most 32"],
    "too_many_waypoints": ["waypoints", "at most 1000"], "huge_declared_body": ["500000000", "at most"],
    "huge_streamed_mission": ["larger than"], "diagnose_without_token": ["token"],
    "diagnose_from_foreign_page": ["cross-origin", "evil.example"],
    "gain_absurd": ["position", "kp", "less than or equal to 10"],
    "gain_command_unit_absurd": ["height", "kp", "command span"],
    "gain_filter_absurd": ["cf_time_constant_s", "greater than or equal to 0.02"],
    "lqr_absurd": ["inner_lqr", "r", "command span"],
    "mission_bad_override": ["gains_overrides", "position", "kp", "greater than or equal to 0"],
    "mission_bad_sim_override": ["sim_overrides", "dt_s", "greater than 0"],
    "mission_start_outside": ["start_position_m", "flyable zone"], "foreign_host": ["evil.example", "not this station"],
    "foreign_origin_command": ["cross-origin"], "non_ascii_token": ["token not valid"],
    "lease_by_name": ["held by operator"], "preset_with_slash": ["name", "'a/b'", "letters, digits"],
}


@pytest.fixture(scope="module")
def state(tmp_path_factory):
    s = make_state(tmp_path_factory.mktemp("hostile"))
    yield s
    s.session.stop()


@pytest.fixture(scope="module")
def client(state):
    with client_for(state) as c:
        yield c


@pytest.fixture(scope="module")
def ctl(client):
    return control(client, "alice")


@pytest.mark.parametrize("name", sorted(CASES))
def test_each_hostile_case_is_a_clear_4xx_and_changes_nothing(name, client, ctl, state):
    case, status = CASES[name]
    missions, gains = state.missions.names(), state.session.gains
    t0 = state.session.snapshot()["t"]
    r = case(client, auth(), ctl)
    assert r.status_code == status, (name, r.status_code, r.text[:300])
    text = detail_text(r)
    for w in WORDS[name]:
        assert w in text, (name, w, text[:300])
    assert len(r.content) < 20_000                      # bounded answer
    assert "Traceback" not in text and str(state.settings.data_dir) not in text
    assert state.missions.names() == missions and state.session.gains == gains
    assert client.get("/api/missions").status_code == 200
    assert state.session.running.is_set() and state.session.snapshot()["t"] >= t0


def test_the_lease_is_a_secret_renewed_only_by_its_holder(client, ctl):
    r = client.post("/api/control/acquire", json={"operator": "alice"}, headers=auth())
    assert r.status_code == 409 and "lease" not in r.json()
    r = client.post("/api/control/acquire", json={"operator": "alice"}, headers=ctl)
    assert r.status_code == 200 and r.json()["lease"] == ctl["X-Control-Lease"]
    assert client.post("/api/control/release", headers=auth("forged")).json()["released"] is False


def test_lease_expiry_uses_the_authority_clock():
    from fastapi import HTTPException
    from backend.security import ControlAuthority
    now = [0.0]
    a = ControlAuthority("tok-12345678", 60.0, clock=lambda: now[0])
    lease = a.acquire("alice")
    with pytest.raises(HTTPException):
        a.acquire("mallory")
    now[0] = 61.0
    assert a.acquire("mallory").id != lease.id


def test_foreign_websocket_origin_is_refused_and_own_origin_served(client):
    from starlette.websockets import WebSocketDisconnect
    with pytest.raises(WebSocketDisconnect):
        with client.websocket_connect("/ws/telemetry", headers={"Origin": "http://evil.example"}) as ws:
            ws.receive_text()
    with client.websocket_connect("/ws/telemetry", headers={"Origin": "http://testserver"}) as ws:
        assert "t" in ws.receive_json()


def test_two_gain_changes_at_once_are_both_applied(client, ctl, state):
    """Each round two threads change different fields at the same moment; neither change is lost."""
    for k in range(8):
        a, b = 0.30 + 0.01 * k, 0.050 + 0.001 * k
        go = threading.Barrier(2)
        codes = []

        def patch(body):
            go.wait()
            codes.append(client.patch("/api/params", json=body, headers=ctl).status_code)
        ts = [threading.Thread(target=patch, args=(p,)) for p in ({"limits": {"vlimit": a}}, {"limits": {"tlimit": b}})]
        for t in ts:
            t.start()
        for t in ts:
            t.join(30)
        assert codes == [200, 200]
        g = client.get("/api/params").json()["limits"]
        assert (g["vlimit"], g["tlimit"]) == (a, b)


def test_builtin_missions_cannot_be_overwritten(client):
    r = client.post("/api/missions", json={**MISSION, "name": "scenario1"}, headers=auth())
    assert r.status_code == 409 and "built-in" in r.json()["detail"]
    assert client.get("/api/missions/scenario1").json()["waypoints"] != MISSION["waypoints"]


def test_names_are_validated_with_a_clear_message(client, ctl):
    r = client.post("/api/missions", json={**MISSION, "name": "../x"}, headers=auth())
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["name"]
    r = client.get("/api/missions/a/b")
    assert r.status_code == 422 and "letters, digits" in detail_text(r)
    assert client.post("/api/params/presets/ok-name", headers=ctl).status_code == 201
    assert client.post("/api/params/presets/ok-name/load", headers=ctl).status_code == 200


def test_a_bad_yaml_mission_is_one_line_naming_line_and_field(client):
    bad = b"name: y1\nduration_s: 30\nwaypoints:\n  - {x_m: 0, y_m: 0, height_m: 0.5}\n  - {x_m: 9.0, y_m: 0, height_m: 0.5}\n"
    r = client.post("/api/missions", content=bad, headers={**auth(), "Content-Type": "application/yaml"})
    (e,) = r.json()["detail"]
    assert r.status_code == 422 and e["loc"] == ["waypoints", 1, "x_m"] and e["msg"].startswith("line 5:")
    r = client.post("/api/missions", content=b"name: y2\nwaypoints: [1, 2\n",
                    headers={**auth(), "Content-Type": "application/yaml"})
    (e,) = r.json()["detail"]
    assert r.status_code == 422 and "\n" not in e["msg"] and "line 3" in e["msg"]
    r = client.post("/api/missions", content=b'{"name": "j", \n "waypoints": [1,,]}',
                    headers={**auth(), "Content-Type": "application/json"})
    (e,) = r.json()["detail"]
    assert r.status_code == 422 and "\n" not in e["msg"] and "line 2" in e["msg"]


def test_a_symlink_in_the_recordings_folder_is_never_served(client, state, tmp_path):
    secret = tmp_path / "secret.csv"
    secret.write_text("t,pwm1\n0,1\n")
    (state.recordings_dir / "leak.csv").symlink_to(secret)
    assert client.get("/api/recordings/leak.csv", headers=auth()).status_code == 404
    assert "leak.csv" not in [x["name"] for x in client.get("/api/recordings").json()]
    r = client.post("/api/diagnose", params={"recording": "leak.csv"}, headers=auth())
    assert r.status_code == 404


# --------------------------------------------------------------------------- diagnosis jobs
@pytest.fixture
def diag_state(tmp_path, monkeypatch):
    """A station whose diagnosis jobs wait on `release` (so jobs pile up deterministically): the worker
    pool is replaced by a thread here (the admission is what is tested, not the worker processes)."""
    import concurrent.futures as cf
    import backend.api.diagnosis as D
    release = threading.Event()
    pool = cf.ThreadPoolExecutor(max_workers=1)

    def slow(*a, **k):
        release.wait(30)
        return {"status": "failed", "error": "stopped by the test"}
    monkeypatch.setattr(D.workers, "submit", lambda settings, fn, *args: pool.submit(slow, *args))
    s = make_state(tmp_path, start=False)
    yield s, release
    release.set()
    pool.shutdown()


def test_diagnosis_jobs_are_capped_and_rate_limited(diag_state):
    import backend.api.diagnosis as D
    s, release = diag_state
    body = b"t,pwm1,pwm2,pwm3,pwm4\n0,0.06,0.06,0.06,0.06\n0.005,0.06,0.06,0.06,0.06\n"
    with client_for(s) as c:
        codes = [c.post("/api/diagnose", content=body, headers={**auth(), "Content-Type": "text/csv"}).status_code
                 for _ in range(D.MAX_PENDING + 1)]
        assert codes == [202] * D.MAX_PENDING + [429]
        release.set()
        wait_for(lambda: all(j.status == "failed" for j in s.extras["diagnosis_jobs"].values()), timeout=30)
    now = [0.0]
    adm = D.Admission(clock=lambda: now[0])
    for _ in range(D.RATE_JOBS):
        adm.admit({})
    with pytest.raises(D.HTTPException) as e:
        adm.admit({})
    assert e.value.status_code == 429 and "per 60 s" in e.value.detail
    now[0] = D.RATE_WINDOW_S + 1
    adm.admit({})


@pytest.mark.slow
def test_a_gzip_bomb_fails_its_job_alone_with_a_clear_reason(tmp_path):
    s = make_state(tmp_path, start=False)
    with client_for(s) as c:
        r = c.post("/api/diagnose", content=gzip_bomb(), headers={**auth(), "Content-Type": "application/gzip"})
        assert r.status_code == 202
        job = r.json()["job"]
        st = wait_for(lambda: (x := c.get(f"/api/diagnose/{job}").json())["status"] in ("done", "failed") and x,
                      timeout=60)
        assert st["status"] == "failed" and "compression bomb" in st["error"]
        assert st["error"].startswith("upload.csv.gz:") and str(tmp_path) not in st["error"]
        assert list((tmp_path / "uploads").iterdir()) == []


def test_an_oversized_upload_is_cut_off_while_streaming_and_not_kept(tmp_path, monkeypatch):
    import backend.api.diagnosis as D
    import backend.guard as G
    monkeypatch.setitem(G.STREAMED_BODY_BYTES, ("POST", "/api/diagnose"), 1_000_000)
    monkeypatch.setattr(D, "MAX_UPLOAD_BYTES", 1_000_000)
    s = make_state(tmp_path, start=False)

    def body():
        for _ in range(100):           # 6.5 MB, no Content-Length: cut off at 1 MB
            yield b"0" * 65_536
    with client_for(s) as c:
        r = c.post("/api/diagnose", content=body(), headers={**auth(), "Content-Type": "text/csv"})
    assert r.status_code == 413 and "larger than 1000000" in r.text
    assert list((tmp_path / "uploads").iterdir()) == []


# --------------------------------------------------------------------------- storage faults
def test_arm_with_the_disk_full_is_507_and_leaves_the_vehicle_alone(tmp_path, monkeypatch):
    import shutil
    import backend.session as S
    s = make_state(tmp_path)
    try:
        with client_for(s) as c:
            h = control(c)
            real = shutil.disk_usage
            monkeypatch.setattr(S.shutil, "disk_usage", lambda p: real(p)._replace(free=1000))
            before = s.session.vehicle
            r = c.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h)
            assert r.status_code == 507 and str(s.recordings_dir) in r.json()["detail"]
            assert s.session.vehicle is before and s.session.mission_name is None
            assert list(s.recordings_dir.glob("*.csv")) == []
            monkeypatch.setattr(S.shutil, "disk_usage", real)          # space returns
            r = c.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h)
            assert r.status_code == 200 and c.get("/health").status_code == 200
    finally:
        s.session.stop()


def test_a_read_only_recordings_folder_is_503_naming_it(tmp_path, monkeypatch):
    import backend.session as S
    s = make_state(tmp_path)

    def refuse(*a, **k):
        raise OSError(errno.EROFS, "Read-only file system")
    try:
        with client_for(s) as c:
            h = control(c)
            monkeypatch.setattr(S, "BackgroundRecorder", refuse)
            r = c.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h)
            assert r.status_code == 503 and "Read-only" in r.json()["detail"]
            assert str(s.recordings_dir) in r.json()["detail"] and s.session.mission_name is None
    finally:
        s.session.stop()


def test_disk_full_mid_flight_is_reported_refuses_takeoff_and_clears_when_space_returns(tmp_path, monkeypatch):
    import shutil
    import backend.session as S
    monkeypatch.setattr(S, "STORAGE_PROBE_S", 0.0)
    real = shutil.disk_usage
    s = make_state(tmp_path)
    try:
        with client_for(s) as c:
            h = control(c)
            assert c.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h).status_code == 200
            w = s.session._writer

            def full(rows):
                raise OSError(errno.ENOSPC, "No space left on device")
            monkeypatch.setattr(S.shutil, "disk_usage", lambda p: real(p)._replace(free=1000))
            w.write_rows = full
            wait_for(lambda: s.session.storage_error)
            r = c.get("/health")
            assert r.status_code == 503 and "No space left" in r.json()["storage_error"]
            r = c.post("/api/vehicle/takeoff", headers=h)
            assert r.status_code == 507 and "arm again" in r.json()["detail"]
            monkeypatch.setattr(S.shutil, "disk_usage", real)          # space returns
            wait_for(lambda: c.get("/health").status_code == 200)
            assert c.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h).status_code == 200
            assert c.post("/api/vehicle/takeoff", headers=h).status_code == 200
    finally:
        s.session.stop()
