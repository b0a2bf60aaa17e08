"""A first run answers at once: `qball serve` with an empty numba cache serves /health and the console while the
flight loop compiles in a child process (status "starting", its progress, Arm and Take off refused in words, Land
and Abort taken), then runs and arms; `qball sim` shows one progress line while it compiles.

The empty cache is a fresh folder under QBALL_NUMBA_CACHE (sim.numba_cache_dir), as on a fresh clone: the serve
test's.  The `qball sim` test compiles only sim/flight.py's functions (a copy of the warm cache without them):
its line is the same whatever is compiled, and one whole cold compile per run of this module is enough.  Nothing
here asserts a time: every wait polls with a generous bound.
"""
import io
import os
import socket
import subprocess
import sys
import time

import httpx
import pytest

from backend import firstrun

TOKEN = "first-run-token"
COMPILE_WAIT_S = 900     # a cold compile on a loaded 2-core machine: minutes at worst


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _cold_env(tmp_path):
    return {**os.environ, "QBALL_NUMBA_CACHE": str(tmp_path / "numba-cache")}


def _poll(fn, what, wait_s=COMPILE_WAIT_S):
    end = time.monotonic() + wait_s
    while time.monotonic() < end:
        try:
            out = fn()
        except httpx.HTTPError:
            out = None
        if out:
            return out
        time.sleep(0.2)
    pytest.fail(f"{what}: not within {wait_s} s")


@pytest.mark.slow
@pytest.mark.e2e
def test_serve_answers_while_the_simulator_compiles_then_arms(tmp_path):
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "backend.cli", "serve", "--no-view", "--port", str(port),
                             "--data-dir", str(tmp_path / "data"), "--token", TOKEN],
                            env=_cold_env(tmp_path), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    base, auth = f"http://127.0.0.1:{port}", {"Authorization": f"Bearer {TOKEN}"}
    try:
        # the first answer comes while the flight loop is still compiling in the child process
        first = _poll(lambda: httpx.get(base + "/health", timeout=5), "/health answering")
        h = first.json()
        assert first.status_code == 200, h              # starting is not an error (red, 503)
        assert h["status"] == "starting" and h["preparing"] is not None, h
        assert 0 <= h["preparing"]["progress_pct"] < 100
        assert h["preparing"]["text"].startswith("preparing the simulator: ")
        assert httpx.get(base + "/api/status", timeout=5).json()["preparing"]["text"].startswith("preparing")

        lease = httpx.post(base + "/api/control/acquire", json={"operator": "first run"}, headers=auth,
                           timeout=10).json()["lease"]
        control = {**auth, "X-Control-Lease": lease}
        r = httpx.post(base + "/api/vehicle/arm", json={"mission": "hover"}, headers=control, timeout=10)
        assert r.status_code == 409 and "preparing the simulator" in r.json()["detail"], r.text
        r = httpx.post(base + "/api/vehicle/takeoff", headers=control, timeout=10)
        assert r.status_code == 409 and "preparing the simulator" in r.json()["detail"], r.text
        # Land and Abort are never refused: they say nothing flies
        for cmd in ("land", "abort"):
            r = httpx.post(base + f"/api/vehicle/{cmd}", headers=auth, timeout=10)
            assert r.status_code == 200 and r.json()["note"].startswith("nothing flies"), r.text

        # progress only grows, and the station becomes ready by itself
        seen = [h["preparing"]["progress_pct"]]

        def ready():
            j = httpx.get(base + "/health", timeout=5).json()
            if j["preparing"] is not None:
                seen.append(j["preparing"]["progress_pct"])
            return j if j["status"] == "ok" else None
        h = _poll(ready, "the loop running after the compile")
        assert h["preparing"] is None and h["loop_running"]
        assert seen == sorted(seen)
        # the lease may have lapsed during a long compile (nothing kept it alive), or not (a short one): take
        # control again with it, which renews it when it still holds and gives a new one when it lapsed
        r = httpx.post(base + "/api/control/acquire", json={"operator": "first run"}, headers=control, timeout=10)
        assert r.status_code == 200, r.text
        lease = r.json()["lease"]
        control = {**auth, "X-Control-Lease": lease}
        r = httpx.post(base + "/api/vehicle/arm", json={"mission": "hover"}, headers=control, timeout=30)
        assert r.status_code == 200, r.text
        assert httpx.post(base + "/api/vehicle/takeoff", headers=control, timeout=10).status_code == 200
    finally:
        proc.terminate()
        err = proc.communicate(timeout=60)[1]
    assert "preparing the simulator in the background" in err
    assert "Traceback" not in err


def _flight_module_cold_env(tmp_path):
    """A copy of this checkout's numba cache without sim/flight.py's entries: `qball sim` finds the flight loop
    to compile (backend.firstrun.modules_to_compile) and compiles that module's functions, loading the others.
    (The empty cache, a fresh clone's whole compile, is the serve test's: one cold compile in this module.)"""
    import shutil

    import sim
    if sim.NUMBA_CACHE is None:
        pytest.skip("no writable numba cache to copy")
    base = tmp_path / "numba-cache"
    shutil.copytree(sim.NUMBA_CACHE, base / sim.NUMBA_CACHE.name)      # mtimes kept: the rest stays warm
    gone = [f.unlink() for f in (base / sim.NUMBA_CACHE.name).rglob("flight.*.nb[ic]")]
    assert gone, "no cached sim/flight.py functions to remove"
    return {**os.environ, "QBALL_NUMBA_CACHE": str(base)}


@pytest.mark.slow
def test_qball_sim_prints_one_progress_line_on_a_first_run(tmp_path):
    env = _flight_module_cold_env(tmp_path)
    cmd = [sys.executable, "-m", "backend.cli", "sim", "hover", "--duration", "1", "--no-figures",
           "--out", str(tmp_path / "out")]
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=COMPILE_WAIT_S)
    assert out.returncode == 0, out.stderr
    lines = [ln for ln in out.stderr.splitlines() if firstrun.PROGRESS_WORDS in ln]
    assert len(lines) == 1, out.stderr
    assert lines[0].startswith("qball sim: compiling the simulator") and "done in" in lines[0]
    assert "\r" not in out.stderr           # not a terminal: written once, not redrawn
    # the cache is warm now: nothing is printed
    again = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=COMPILE_WAIT_S)
    assert again.returncode == 0 and firstrun.PROGRESS_WORDS not in again.stderr, again.stderr


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_progress_line_redraws_in_place_on_a_terminal():
    tty = _Tty()
    line = firstrun.ProgressLine("qball sim", tty)
    for done in (0, 10, 40):
        line(done, 40)
    line.end(3.25)
    text = tty.getvalue()
    assert text.count("\n") == 1 and text.endswith("100 %, 3.2 s\n")
    assert [p.rsplit(": ", 1)[1] for p in text.split("\r")[1:-1]] == ["0 %", "25 %", "100 %"]


def test_progress_line_is_written_once_elsewhere():
    buf = io.StringIO()
    line = firstrun.ProgressLine("qball sim", buf)
    for done in range(5):
        line(done, 4)
    line.end(12.0)
    assert buf.getvalue() == f"qball sim: {firstrun.PROGRESS_WORDS}: done in 12.0 s\n"


def test_the_flight_modules_define_what_the_loop_compiles():
    # every module of the 200 Hz tick is listed (a renamed one would stop the first-run notice and progress)
    names = {d.py_func.__module__ for d in firstrun.flight_dispatchers()}
    assert {firstrun._module_name(rel) for rel in firstrun.FLIGHT_MODULES} == names


def test_the_warmup_is_over_as_soon_as_the_loops_run():
    """/health said "ok" (the loops ran) beside "preparing: 99 % (starting the control loop)" until the warm-up's
    watcher looked again (every 50 ms; the fresh-clone CI run caught it): the loops running ends it, whoever asks."""
    running = []
    w = firstrun.Warmup(on_ready=lambda: None, loops_running=lambda: bool(running))
    w.done, w.phase = w.total, "starting"      # the compile is done, the loops are being started
    assert w.status()["progress_pct"] == 99 and "starting the control loop" in w.status()["text"]
    with pytest.raises(Exception, match="preparing the simulator"):
        w.refuse()
    running.append(True)
    assert w.status() is None
    w.refuse()                                 # Arm is no longer refused
