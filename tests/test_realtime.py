"""Realtime isolation: analysis in worker processes, recordings written off the loop thread, telemetry encoded once."""
from __future__ import annotations

import asyncio
import gzip
import os

import numpy as np
import pytest

from backend import workers
from backend.broadcast import TelemetryHub
from backend.recorder import BackgroundRecorder
from backend.settings import load_settings
from sim.readers import read_recording
from server_fixtures import auth, client_for, make_state, wait_for


def test_analysis_runs_in_another_process_at_a_lower_priority():
    settings = load_settings()
    pid, nice = workers.submit(settings, _pid_and_nice).result(timeout=120)
    assert pid != os.getpid()
    assert nice >= os.nice(0) + min(settings.analysis_nice, 19 - os.nice(0))


def _pid_and_nice():
    return os.getpid(), os.nice(0)


def test_job_channel_carries_progress_and_cancel():
    ch = workers.channel()
    ch.report(0.25, "fitting")
    assert ch.read()["progress"] == 0.25 and ch.read()["message"] == "fitting" and ch.read()["running"]
    ch.cancel()
    with pytest.raises(workers.JobCancelled):
        ch.report(0.5, "more")


@pytest.fixture(scope="module")
def flight_csv(tmp_path_factory):
    from sim.flight import Flight
    from sim.guidance.waypoints import Waypoint
    from sim.recording import Recording, write_recording
    f = Flight(waypoints=[Waypoint(0.0, 0.0, 0.8, 0.0, 60.0)], seed=2)
    f.set_input("throttle", 0.6)
    log = f.run(40.0)
    path = tmp_path_factory.mktemp("flight") / "hover.csv"
    write_recording(path, Recording.from_array(f.columns, log, {"vehicle": "qball_x4"}))
    return path


@pytest.mark.slow
def test_a_diagnosis_job_runs_in_a_worker_and_can_be_cancelled(tmp_path, flight_csv):
    s = make_state(tmp_path, start=False)
    with client_for(s) as c:
        ids = []
        for _ in range(2):      # the second waits behind the first when the pool is busy, or runs beside it
            r = c.post("/api/diagnose", content=flight_csv.read_bytes(), headers={**auth(), "Content-Type": "text/csv"})
            assert r.status_code == 202, r.text
            ids.append(r.json()["job"])
        r = c.delete(f"/api/diagnose/{ids[1]}", headers=auth())
        assert r.status_code == 200
        assert c.delete(f"/api/diagnose/{ids[1]}").status_code == 401
        st = wait_for(lambda: (x := c.get(f"/api/diagnose/{ids[1]}").json())["status"] not in ("queued", "running")
                      and x, timeout=300)
        # cancelled before it started, or at its next progress step; never left running
        assert st["status"] in ("cancelled", "done"), st
        done = wait_for(lambda: (x := c.get(f"/api/diagnose/{ids[0]}").json())["status"] in ("done", "failed") and x,
                        timeout=600)
        assert done["status"] == "done", done["error"]
        assert done["progress"] == 1.0 and done["result"] and done["report"]


def test_recorder_writes_gzip_in_batches_and_loses_nothing_on_close(tmp_path):
    names = ["t", "pwm1", "pwm2", "pwm3", "pwm4", "mocap_x"]
    rows = np.random.default_rng(3).normal(size=(3000, len(names)))
    rows[:, 0] = np.arange(3000) * 0.005
    rows[::7, 5] = np.nan                                  # lost tracking: blank fields
    w = BackgroundRecorder(tmp_path / "r.csv.gz", names, {"mission": "x"}, flush_s=0.2)
    for r in rows:
        w.put(r)
    w.close()
    assert not w.alive and w.rows == len(rows) and not w.error
    with gzip.open(tmp_path / "r.csv.gz", "rt") as f:
        assert f.readline() == "# mission: x\n"
    rec = read_recording(tmp_path / "r.csv.gz")
    got = np.column_stack([rec[n] for n in names])
    np.testing.assert_array_equal(np.isnan(got), np.isnan(rows))
    np.testing.assert_array_equal(got[~np.isnan(got)], rows[~np.isnan(rows)])      # exact: shortest round trip


def test_recorder_reports_a_write_error_without_raising_on_the_loop(tmp_path):
    import errno
    w = BackgroundRecorder(tmp_path / "r.csv.gz", ["t", "pwm1", "pwm2", "pwm3", "pwm4"], flush_s=0.1)

    def full(rows):
        raise OSError(errno.ENOSPC, "No space left on device")
    w.write_rows = full
    w.put(np.zeros(5))                                     # never raises here
    wait_for(lambda: w.error, timeout=30)
    assert w.errno == errno.ENOSPC and "No space left" in w.error
    w.close()


class _FakeSession:
    def __init__(self):
        self.n = 0

    def snapshot(self):
        self.n += 1
        return {"t": self.n * 0.02}


class _Client:
    def __init__(self, stall=False):
        self.frames, self.stall = [], stall

    async def send_text(self, text):
        if self.stall:
            await asyncio.sleep(3600)       # a browser that never reads: the send never completes
        self.frames.append(text)


def test_telemetry_is_encoded_once_per_frame_and_a_stalled_client_slows_nobody(monkeypatch):
    import backend.broadcast as B
    monkeypatch.setattr(B, "SEND_TIMEOUT_S", 0.5)

    async def run():
        hub = TelemetryHub(_FakeSession(), rate_hz=50.0)
        readers = [_Client() for _ in range(3)]
        stalled = _Client(stall=True)
        tasks = [asyncio.create_task(hub.serve(c)) for c in [*readers, stalled]]
        loop = asyncio.get_running_loop()
        deadline = loop.time() + 120
        while min(len(c.frames) for c in readers) < 40:
            ended = [t.exception() for t in tasks[:-1] if t.done()]
            assert not ended and loop.time() < deadline, (ended, [len(c.frames) for c in readers], hub.seq)
            await asyncio.sleep(0.01)
        # the stalled client is dropped after its send timeout; the others never waited on it
        await asyncio.wait({tasks[-1]}, timeout=30)
        assert tasks[-1].done() and isinstance(tasks[-1].exception(), asyncio.TimeoutError)
        for t in tasks[:-1]:
            t.cancel()
        await asyncio.gather(*tasks[:-1], return_exceptions=True)
        return hub, readers

    hub, readers = asyncio.run(run())
    # one encoding per frame: every client got the very same string objects, in order
    common = min(len(c.frames) for c in readers)
    for k in range(common):
        assert len({id(c.frames[k]) for c in readers}) == 1
    assert hub.encoded <= max(len(c.frames) for c in readers) + 1
    assert hub.clients == 0
    assert all(len(c.frames) >= 40 for c in readers)


class _Hovering:
    """What a ReferenceFeeder needs of a vehicle: hovering at the plan's start, its clock, its inputs."""

    def __init__(self):
        self.state, self.t, self.inputs, self.reference = 4, 0.0, {}, None     # 4: continuous hover

    def set_input(self, name, value):
        self.inputs[name] = value

    def set_reference(self, pos, vel, acc, yaw):
        self.reference = np.asarray(pos)


@pytest.mark.slow
def test_the_station_replans_in_a_worker_process_from_the_measured_state(cfg):
    """An IDVD re-plan (sim/planning/feed.py) runs in the station's re-planner process, not a thread of the
    server, and the new plan starts where the vehicle was measured (1.5 x the threshold above its reference)."""
    from sim.control.gains import load_gains
    from sim.planning import load_mission, plan_mission
    from sim.planning.feed import ReferenceFeeder

    settings = load_settings()
    rp = workers.replanner(settings)
    assert rp.submit(os.getpid).result(timeout=120) != os.getpid()
    p0 = plan_mission(load_mission("idvd_obstacle"), cfg).plans[0]
    replan = load_gains().trajectory.replan
    feeder = ReferenceFeeder(p0, replan, executor=rp)
    v = _Hovering()
    feeder.step(v)                                   # the manoeuvre starts: guidance to the trajectory
    assert v.inputs == {"guidance": 1} and feeder.t_start == 0.0
    v.t = 10.0
    st = p0.state_at(10.0 - p0.t_offset_s)
    measured = np.stack([st[0] + [0.0, 0.0, 1.5 * replan.threshold_m], st[1]])
    feeder.step(v, measured)
    assert len(feeder.replans) == 1 and feeder._pending is not None
    wait_for(lambda: feeder._pending.done(), timeout=120)
    v.t += 0.005
    feeder.step(v, measured)                         # taken at the next tick once ready
    assert feeder.replans[0]["feasible"] is True and feeder.plan is not p0
    assert np.allclose(feeder.plan.reference.state(0)[0], measured[0], atol=1e-9)


def test_full_collections_are_paced_between_ticks(monkeypatch):
    """backend/deadlines.py: once installed, generation 2 never collects by itself; after_tick runs it when due."""
    import gc
    from backend import deadlines
    saved = gc.get_threshold()
    monkeypatch.setitem(deadlines._state, "installed", False)
    monkeypatch.setitem(deadlines._state, "runs", 0)
    try:
        deadlines.install(5.0)
        assert gc.get_threshold()[2] >= 2**30 and gc.get_freeze_count() > 0
        t0 = deadlines._state["last"]
        deadlines.after_tick(t0 + 1.0)
        assert deadlines.stats()["full_collections"] == 0          # not due yet
        deadlines.after_tick(t0 + 5.5)
        assert deadlines.stats()["full_collections"] == 1 and deadlines._state["last"] == t0 + 5.5
        deadlines.after_tick(t0 + 6.0)
        assert deadlines.stats()["full_collections"] == 1
    finally:
        gc.unfreeze()
        gc.set_threshold(*saved)


def test_the_loop_thread_runs_real_time_where_permitted_and_only_at_real_speed(tmp_path):
    """backend/deadlines.py: SCHED_FIFO for a real-speed loop (or normal priority, saying why: no
    CAP_SYS_NICE); a loop flying faster than real time never sleeps, so it keeps normal priority."""
    from backend import deadlines
    for speed, sub in ((1.0, "real"), (50.0, "fast")):
        s = make_state(tmp_path / sub, speed=speed, start=False)
        deadlines.apply_settings(s)
        s.session.full_gc_every_s = None      # this test process's heap is every test's: no paced collections
        s.session.start()
        assert s.session.running.wait(60)
        try:
            with client_for(s) as c:
                loop = c.get("/health").json()["loop"]
            policy = os.sched_getscheduler(s.session._thread.native_id)
            if speed == 1.0:
                assert loop["priority"].startswith(("real-time (SCHED_FIFO 10)", "normal (real-time priority 10 refused"))
                assert (policy == os.SCHED_FIFO) == loop["priority"].startswith("real-time")
            else:
                assert loop["priority"] == "normal" and policy == os.SCHED_OTHER
        finally:
            s.session.stop()


def test_loops_of_one_process_tick_on_phases_of_their_own(monkeypatch):
    """backend/deadlines.py first_deadline: each loop's first deadline is on the common grid of the period,
    shifted by frac(k * 0.618...) of it for the k-th loop, at or after `now`; eight loops (the settings' most
    vehicles) are at least 0.09 periods apart (by hand: the closest pair of frac(k * 0.618) for k < 8 is
    k = 0 and 5, frac(3.090) = 0.090), where loops started together would all tick at the same instant."""
    import itertools
    import math
    from backend import deadlines
    monkeypatch.setattr(deadlines, "_loops", itertools.count())
    period, now = 0.005, deadlines._EPOCH + 12.3456
    firsts = [deadlines.first_deadline(period, now) for _ in range(8)]
    assert all(now <= t < now + period for t in firsts)
    phases = sorted(((t - deadlines._EPOCH) / period + 1e-9) % 1.0 for t in firsts)    # 1e-9: 0.99999... is 0
    assert phases[0] < 1e-6                                                  # the first loop: phase 0
    gaps = np.diff(phases + [1.0])
    assert gaps.min() == pytest.approx(math.sqrt(5) * 5 / 2 - 5.5, abs=1e-6)  # frac(5 * 0.618) = 0.0902
    for k, t in enumerate(firsts):                                          # on the k-th phase's grid
        periods = (t - deadlines._EPOCH) / period - (k * deadlines._GOLDEN_FRACTION) % 1.0
        assert periods == pytest.approx(round(periods), abs=1e-6)


def test_loop_timing_keeps_the_last_window_of_ticks():
    """backend/session.py LoopTiming: statistics over the last `window` ticks, misses and worst values over all."""
    from backend.session import LoopTiming
    t = LoopTiming(0.005, window=4)
    assert t.stats()["tick_worst_ms"] == 0.0 and t.stats()["ticks"] == 0
    for k in range(1, 7):                                   # 1 .. 6 ms: the window holds 3, 4, 5, 6
        t.add(k * 1e-3, 0.0)
    s = t.stats()
    assert s["tick_mean_ms"] == pytest.approx(4.5) and s["tick_worst_ms"] == pytest.approx(6.0)
    assert s["deadline_misses"] == 1 and s["ticks"] == 6    # 6 ms > the 5 ms period
    t.add(0.5e-3, 7e-3)                                     # late by more than a period: a miss
    assert t.stats()["deadline_misses"] == 2 and t.stats()["lateness_worst_ms"] == pytest.approx(7.0)
    t.clear_window()
    t.add(0.5e-3, 0.0)
    s = t.stats()
    assert s["tick_worst_ms"] == pytest.approx(0.5) and s["tick_worst_ever_ms"] == pytest.approx(6.0)
    assert s["deadline_misses"] == 2
