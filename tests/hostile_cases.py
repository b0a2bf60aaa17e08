"""Hostile and faulty requests of issue 14, as fixtures shared by the tests and bench/bench_hostile.py.

Each case is a function (client, auth_headers, control_headers) -> response, for any httpx-style
client (Starlette's TestClient or an httpx.Client on a live server).  Generated payloads are
deterministic (no randomness) and built once.
"""
from __future__ import annotations

import functools
import gzip
import io
import json
from pathlib import Path

HERE = Path(__file__).resolve().parent / "hostile"
MISSION = {"name": "m1", "kind": "waypoints", "duration_s": 30,
           "waypoints": [{"x_m": 0.0, "y_m": 0.0, "height_m": 0.5, "heading_deg": 0, "wait_s": 2}]}
YAML = {"Content-Type": "application/yaml"}


def alias_bomb() -> bytes:
    return (HERE / "alias_bomb.yaml").read_bytes()


def deep_yaml(levels: int = 20_000) -> bytes:
    return b"name: deep\nwaypoints: " + b"[" * levels + b"]" * levels + b"\n"


def deep_json(levels: int = 100_000) -> bytes:
    return b'{"name": "deep", "waypoints": ' + b"[" * levels + b"]" * levels + b"}"


@functools.lru_cache(maxsize=None)
def gzip_bomb(text_bytes: int = 64_000_000) -> bytes:
    """A gzip of a recording-shaped CSV that inflates about a thousand times (64 MB of text from ~64 kB)."""
    extra = [f"c{k}" for k in range(60)]
    line = ("0.0,0.05,0.05,0.05,0.05," + ",".join("0.0" for _ in extra) + "\n").encode()
    out = io.BytesIO()
    with gzip.GzipFile(fileobj=out, mode="wb", compresslevel=9, mtime=0) as g:
        g.write(("t,pwm1,pwm2,pwm3,pwm4," + ",".join(extra) + "\n").encode())
        block = line * 100_000
        for _ in range(text_bytes // len(block)):
            g.write(block)
    return out.getvalue()


def waypoints_mission(n: int, name: str = "many") -> dict:
    wps = [{"x_m": 0.1 * (k % 10), "y_m": 0.0, "height_m": 0.5} for k in range(n)]
    return {**MISSION, "name": name, "waypoints": wps}


def _chunks(total: int, size: int = 65_536):
    sent = 0
    while sent < total:
        n = min(size, total - sent)
        sent += n
        yield b"0" * n


# --------------------------------------------------------------------------- the cases
def yaml_alias_bomb(c, auth, ctl):
    return c.post("/api/missions", content=alias_bomb(), headers={**auth, **YAML})


def yaml_deep(c, auth, ctl):
    return c.post("/api/missions", content=deep_yaml(), headers={**auth, **YAML})


def json_deep_mission(c, auth, ctl):
    return c.post("/api/missions", content=deep_json(), headers={**auth, "Content-Type": "application/json"})


def json_deep_params(c, auth, ctl):
    return c.patch("/api/params", content=b'{"limits": ' + b"[" * 100_000 + b"]" * 100_000 + b"}",
                   headers={**ctl, "Content-Type": "application/json"})


def too_many_waypoints(c, auth, ctl):
    return c.post("/api/missions", json=waypoints_mission(1001), headers=auth)


class _RawResponse:
    def __init__(self, raw: bytes):
        head, _, self.content = raw.partition(b"\r\n\r\n")
        self.status_code = int(head.split(b" ", 2)[1])
        self.text = self.content.decode("utf-8", "replace")

    def json(self):
        return json.loads(self.content)


def huge_declared_body(c, auth, ctl):
    """Declares 500 MB and sends 64 kB: refused on the header, before reading."""
    headers = {**auth, "Content-Length": "500000000"}
    if c.base_url.host == "testserver":
        return c.post("/api/missions", content=b"0" * 65_536, headers=headers)
    import socket          # a live server: HTTP clients refuse to send a body shorter than declared
    with socket.create_connection(("127.0.0.1", c.base_url.port), timeout=30) as s:
        lines = [f"POST /api/missions HTTP/1.1", f"Host: 127.0.0.1:{c.base_url.port}", "Connection: close",
                 *(f"{k}: {v}" for k, v in headers.items())]
        s.sendall(("\r\n".join(lines) + "\r\n\r\n").encode() + b"0" * 65_536)
        raw = b""
        while chunk := s.recv(65_536):
            raw += chunk
    return _RawResponse(raw)


def huge_streamed_mission(c, auth, ctl):
    return c.post("/api/missions", content=_chunks(2_000_000), headers=auth)


def diagnose_gzip_bomb(c, auth, ctl):
    return c.post("/api/diagnose", content=gzip_bomb(), headers={**auth, "Content-Type": "application/gzip"})


def diagnose_without_token(c, auth, ctl):
    return c.post("/api/diagnose", content=b"t,pwm1,pwm2,pwm3,pwm4\n0,0,0,0,0\n", headers={"Content-Type": "text/plain"})


def diagnose_from_foreign_page(c, auth, ctl):
    return c.post("/api/diagnose", content=b"t,pwm1,pwm2,pwm3,pwm4\n0,0,0,0,0\n",
                  headers={**auth, "Content-Type": "text/plain", "Origin": "http://evil.example"})


def gain_absurd(c, auth, ctl):
    return c.patch("/api/params", json={"position": {"kp": 1e300}}, headers=ctl)


def gain_command_unit_absurd(c, auth, ctl):
    return c.patch("/api/params", json={"height": {"kp": 1e6}}, headers=ctl)


def gain_filter_absurd(c, auth, ctl):
    return c.patch("/api/params", json={"estimator": {"cf_time_constant_s": 1e-300}}, headers=ctl)


def lqr_absurd(c, auth, ctl):
    return c.patch("/api/params", json={"inner_lqr": {"r": 1e-300}}, headers=ctl)


def mission_bad_override(c, auth, ctl):
    return c.post("/api/missions", json={**MISSION, "name": "ovr", "gains_overrides": {"position": {"kp": -5}}},
                  headers=auth)


def mission_bad_sim_override(c, auth, ctl):
    return c.post("/api/missions", json={**MISSION, "name": "ovr2", "sim_overrides": {"settings": {"dt_s": 0}}},
                  headers=auth)


def mission_start_outside(c, auth, ctl):
    return c.post("/api/missions", json={**MISSION, "name": "far", "start_position_m": [50.0, 0.0, 0.0]},
                  headers=auth)


def foreign_host(c, auth, ctl):
    return c.get("/api/status", headers={"Host": "evil.example"})


def foreign_origin_command(c, auth, ctl):
    return c.post("/api/vehicle/land", headers={**ctl, "Origin": "http://evil.example"})


def non_ascii_token(c, auth, ctl):
    return c.post("/api/vehicle/land", headers={"Authorization": "Bearer caf\xe9".encode("latin-1"),
                                                "X-Control-Lease": "\xff\xfe".encode("latin-1")})


def lease_by_name(c, auth, ctl):
    holder = c.get("/api/status").json()["control"]
    return c.post("/api/control/acquire", json={"operator": holder["operator"] if holder else "x"}, headers=auth)


def preset_with_slash(c, auth, ctl):
    return c.post("/api/params/presets/a/b", headers=ctl)


# name -> (case, the status it must get)
CASES = {
    "yaml_alias_bomb": (yaml_alias_bomb, 422), "yaml_deep": (yaml_deep, 422),
    "json_deep_mission": (json_deep_mission, 422), "json_deep_params": (json_deep_params, 422),
    "too_many_waypoints": (too_many_waypoints, 422), "huge_declared_body": (huge_declared_body, 413),
    "huge_streamed_mission": (huge_streamed_mission, 413), "diagnose_without_token": (diagnose_without_token, 401),
    "diagnose_from_foreign_page": (diagnose_from_foreign_page, 403),
    "gain_absurd": (gain_absurd, 422), "gain_command_unit_absurd": (gain_command_unit_absurd, 422),
    "gain_filter_absurd": (gain_filter_absurd, 422), "lqr_absurd": (lqr_absurd, 422),
    "mission_bad_override": (mission_bad_override, 422), "mission_bad_sim_override": (mission_bad_sim_override, 422),
    "mission_start_outside": (mission_start_outside, 422), "foreign_host": (foreign_host, 400),
    "foreign_origin_command": (foreign_origin_command, 403), "non_ascii_token": (non_ascii_token, 403),
    "lease_by_name": (lease_by_name, 409), "preset_with_slash": (preset_with_slash, 422),
}


# cases whose work continues after the answer (the bench waits for the job); tested in test_hostile.py
BENCH_EXTRA = {"diagnose_gzip_bomb": diagnose_gzip_bomb}


def detail_text(r) -> str:
    try:
        return json.dumps(r.json()["detail"])
    except (ValueError, KeyError):
        return r.text


@functools.lru_cache(maxsize=None)
def many_errors_yaml(size_bytes: int = 12_000) -> bytes:
    """A YAML mission of about size_bytes whose every waypoint value is wrong: three errors per 30-byte line
    (issue 21: 6 KB with 750 errors held the server 41.6 s, 12 KB 141 s, while each error re-parsed the document)."""
    lines = ["name: many-errors", "waypoints:"]
    k = 0
    while sum(len(s) + 1 for s in lines) < size_bytes:
        lines.append(f"- {{x_m: a{k}, y_m: b, height_m: c}}")
        k += 1
    return ("\n".join(lines) + "\n").encode()
