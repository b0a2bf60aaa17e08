"""Gains from a flight over REST: the tune job in a worker, its proposal, applying the chosen values through the
gain path, known-good gains, step responses of a recording, and the gains a recording carries in its header."""
import shutil

import pytest

from server_fixtures import auth, client_for, control, make_state, wait_for


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    from sim.mission import load_waypoint_mission
    from sim.scenario import fly_mission
    out = tmp_path_factory.mktemp("tune") / "20260101-000000_scenario1.csv"
    fly_mission(load_waypoint_mission("scenario1"), seed=1, out_csv=out)
    return out


@pytest.mark.slow
def test_recording_carries_its_gains(flight):
    from sim.control.gains import GainsConfig, load_gains
    from sim.readers import read_recording

    rec = read_recording(flight)
    assert GainsConfig.model_validate_json(rec.meta["gains"]) == load_gains()


def test_step_response_recovers_a_known_second_order_loop():
    """Out of the fitted model: set-point steps through w^2 / (s^2 + 2 zeta w s + w^2) plus noise; the
    estimate's overshoot is the analytic one."""
    import numpy as np
    from scipy import signal

    from sim.analysis.step_response import load_step_settings, estimate_axis

    st = load_step_settings()
    a = st.axes["x"]
    rng = np.random.default_rng(7)
    t = np.arange(0, 120, 0.005)
    x = np.zeros_like(t)
    for t0, v in zip(np.sort(rng.uniform(5, 110, 8)), rng.choice([-1.0, 1.0], 8)):
        x[t >= t0] += v
    w, z = 2.0, 0.4
    _, y, _ = signal.lsim(([w * w], [1, 2 * z * w, w * w]), x, t)
    y = y + rng.normal(0, 0.003, len(t))
    e = estimate_axis(t, x, y, a, st)
    step = np.asarray(e["step"])
    assert step[-1] == pytest.approx(1.0, abs=0.03)
    assert 100 * (step.max() - 1) == pytest.approx(100 * np.exp(-np.pi * z / np.sqrt(1 - z * z)), abs=3.0)
    assert e["explained"] > 0.95


@pytest.mark.slow
def test_tune_job_proposes_and_the_operator_applies_what_they_tick(tmp_path, flight):
    s = make_state(tmp_path)
    try:
        shutil.copy(flight, s.recordings_dir / flight.name)
        before = s.session.gains
        with client_for(s) as c:
            assert c.post("/api/tune", params={"recording": flight.name}).status_code == 401
            assert c.post("/api/tune", params={"recording": "nosuch.csv"}, headers=auth()).status_code == 404
            r = c.post("/api/tune", params={"recording": flight.name}, headers=auth())
            assert r.status_code == 202, r.text
            job = r.json()["job"]
            st = wait_for(lambda: (x := c.get(f"/api/tune/{job}").json())["status"] in ("done", "failed") and x,
                          timeout=600, period=0.5)
            assert st["status"] == "done", st["error"]
            rep = st["result"]["report"]
            assert "heading" in rep["not_excited"]
            assert s.session.gains == before                    # a proposal is never applied by itself
            png = c.get(st["steps"])
            assert png.status_code == 200 and png.content[:4] == b"\x89PNG"
            changes = rep["changes"]
            assert "position.kd" in changes
            # the operator ticks one value: only it is sent, through PATCH /api/params (bounds, margins)
            lease = control(c)
            c.post("/api/params/presets/known-good", headers=lease)
            new = changes["position.kd"]["proposed"]
            r = c.patch("/api/params", json={"position": {"kd": new}}, headers=lease)
            assert r.status_code == 200, r.text
            assert s.session.gains.position.kd == pytest.approx(new)
            assert s.session.gains.position.kp == before.position.kp
            # one click back to the known-good gains
            assert c.post("/api/params/presets/known-good/load", headers=lease).status_code == 200
            assert s.session.gains.position.kd == before.position.kd
            sr = c.get(f"/api/recordings/{flight.name}/step_response").json()
            assert sr["flown"]["x"]["step"] and sr["predicted"]["x"]["step"]
            assert "why" in sr["flown"]["z"] or "step" in sr["flown"]["z"]
            fig = c.get(f"/api/recordings/{flight.name}/step_response", params={"figure": True})
            assert fig.content[:4] == b"\x89PNG"
    finally:
        s.session.stop()
