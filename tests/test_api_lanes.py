"""Land has a path of its own (backend/lanes.py): heavy work held blocked never delays it (issue 21, item 3).

Mechanisms, not wall times: a live server (uvicorn on a free loopback port, in a thread) whose worker jobs
and anyio's shared thread pool are held blocked by test hooks, and Land still answers; the heavy gate
refuses past its bound; a client that leaves cancels its job; a refusal's YAML lines come from one parse.
"""
from __future__ import annotations

import concurrent.futures as cf
import socket
import threading
import time
from urllib.parse import urlsplit

import httpx
import pytest
import uvicorn

from backend import workers, lanes
from backend.api import missions
from backend.app import create_app
from hostile_cases import YAML, many_errors_yaml
from server_fixtures import auth, client_for, make_state, wait_for
from sim.recording import write_recording
from test_console_api import flight

ANSWER_S = 30.0       # a liveness bound for the client (the bench measures the latency: bench/bench_hostile.py)
POOL_THREADS = 40     # anyio's default thread limiter: what every sync route shares


@pytest.fixture
def live(tmp_path, monkeypatch):
    state = make_state(tmp_path)
    write_recording(state.recordings_dir / "20240101-000000_hover.csv", flight())
    held: list[cf.Future] = []
    monkeypatch.setattr(workers, "submit", lambda *a, **k: held.append(cf.Future()) or held[-1])  # never done
    server = uvicorn.Server(uvicorn.Config(create_app(state), host="127.0.0.1", port=0, log_level="warning"))
    t = threading.Thread(target=server.run, daemon=True)
    t.start()
    wait_for(lambda: server.started, timeout=60)
    port = server.servers[0].sockets[0].getsockname()[1]
    yield state, f"http://127.0.0.1:{port}", held
    server.should_exit = True
    t.join(10)
    state.session.stop()


def _in_background(fn):
    box = {}

    def run():
        try:
            box["r"] = fn()
        except httpx.HTTPError as e:
            box["e"] = e
    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th, box


def _raw_get(base: str, target: str, headers: dict) -> socket.socket:
    """A GET sent on a socket of its own and left waiting: closing the socket is the client leaving, at once
    (an httpx request in flight keeps its connection until its own timeout, whatever closes its client)."""
    url = urlsplit(base)
    sock = socket.create_connection((url.hostname, url.port))
    lines = "".join(f"{k}: {v}\r\n" for k, v in headers.items())
    sock.sendall(f"GET {target} HTTP/1.1\r\nHost: localhost\r\n{lines}\r\n".encode())
    return sock


@pytest.mark.slow
def test_land_answers_while_heavy_jobs_the_thread_pool_and_validation_are_held(live, monkeypatch):
    state, base, held = live
    limit = state.settings.heavy_requests_max
    plot = f"{base}/api/recordings/20240101-000000_hover.csv/plot"
    # 1. heavy requests up to the bound, each waiting for a worker job that never finishes
    clients = [_raw_get(base, f"/api/recordings/20240101-000000_hover.csv/plot?points={100 + k}", auth())
               for k in range(limit)]
    wait_for(lambda: len(held) == limit and lanes.heavy_gate(state).busy == limit)
    # 2. one more is refused at once, in words, with Retry-After
    r = httpx.get(plot, params={"points": 999}, headers=auth(), timeout=ANSWER_S)
    assert r.status_code == 503 and "at most" in r.json()["detail"] and "Retry-After" in r.headers
    assert httpx.get(plot.removesuffix("/plot"), headers=auth(), timeout=ANSWER_S).status_code == 503
    # 3. every thread of anyio's shared pool held by a sync route (GET /api/status waits on a hook)
    release = threading.Event()
    inside = threading.Semaphore(0)
    stats = state.session.timing.stats
    monkeypatch.setattr(state.session.timing, "stats", lambda: (inside.release(), release.wait(), stats())[-1])
    status = [_in_background(lambda: httpx.get(f"{base}/api/status", timeout=ANSWER_S)) for _ in range(POOL_THREADS + 5)]
    for _ in range(POOL_THREADS):
        assert inside.acquire(timeout=ANSWER_S)           # all 40 threads are inside the hook
    # 4. a mission upload held on the validation lane
    parsing = threading.Event()
    parse = missions.parse_body
    monkeypatch.setattr(missions, "parse_body", lambda *a: (parsing.set(), release.wait(), parse(*a))[-1])
    _in_background(lambda: httpx.post(f"{base}/api/missions", content=many_errors_yaml(), headers={**auth(), **YAML},
                                      timeout=ANSWER_S))
    assert parsing.wait(ANSWER_S)
    # Land and Abort answer all the same (no lease needed), and the loop has the command
    r = httpx.post(f"{base}/api/vehicle/land", headers=auth(), timeout=ANSWER_S)
    assert r.status_code == 200 and r.json()["land"] is True
    assert httpx.post(f"{base}/api/vehicle/abort", headers=auth(), timeout=ANSWER_S).status_code == 200
    assert httpx.post(f"{base}/api/vehicle/land", timeout=ANSWER_S).status_code == 401     # the token still gates it
    # 5. the heavy clients leave: their queued jobs are cancelled and their slots freed
    for c in clients:
        c.shutdown(socket.SHUT_RDWR)
        c.close()
    wait_for(lambda: all(f.cancelled() for f in held) and lanes.heavy_gate(state).busy == 0, timeout=ANSWER_S)
    release.set()
    for th, box in status:
        th.join(ANSWER_S)
        assert box["r"].status_code == 200


def test_land_reaches_the_loop_on_the_safety_lane(tmp_path):
    from sim.guidance.waypoints import INPUT_SLOTS
    state = make_state(tmp_path)
    try:
        with client_for(state) as c:
            assert c.post("/api/vehicle/land", headers=auth()).status_code == 200
            wait_for(lambda: state.session.vehicle.inp[INPUT_SLOTS["land"]] == 1.0)
    finally:
        state.session.stop()


def test_a_hostile_yaml_is_parsed_once_and_its_refusal_bounded(tmp_path, monkeypatch):
    import yaml
    state = make_state(tmp_path, start=False)
    composed = []
    compose = yaml.compose
    monkeypatch.setattr(yaml, "compose", lambda *a, **k: composed.append(1) or compose(*a, **k))
    body = many_errors_yaml(12_000)
    with client_for(state) as c:
        r = c.post("/api/missions", content=body, headers={**auth(), **YAML})
    assert r.status_code == 422
    errors = r.json()["detail"]
    assert len(composed) == 1                          # one parse for all the lines (was one per error)
    assert len(errors) == missions.MAX_REPORTED_ERRORS + 1
    assert errors[0]["loc"][:2] == ["waypoints", 0] and errors[0]["msg"].startswith("line 3: ")
    more = int(errors[-1]["msg"].split()[1])
    assert more > 900 and "more problems" in errors[-1]["msg"]     # ~1000 errors in 12 KB, the count said
