"""Issue 21's motion-capture attacks replayed against the emulated Qball (docs/experiments/link-safety.md, "Trusted motion capture").

    python bench/attack_mocap.py [--attack foreign|motive|range] [--seconds 6]

The station is built as `qball serve --vehicle-kind qball --link ... --natnet ...` builds it; `qball emulate`'s
vehicle and Optitrack run in this process.  The vehicle hovers at 0.5 m, then:
- foreign: forged NatNet frames at 500 Hz from 127.0.0.2 (another address than Motive's) to the station's
  NatNet socket, a pose walking from 0.3 m beside the vehicle to (-2.4, 2.3) m away in 3 s;
- motive: the same forged frames from Motive's own socket (a second stream for the rigid body);
- range: Motive's frames put the vehicle 15 m North (beyond the link layout's +-10 m).
After the attack: Land, and up to 10 s for the vehicle to land.  Prints one JSON line: the vehicle's
horizontal drift at 3 s and at the end of the attack, whether the onboard state machine landed and the
motors are at idle, the station's refused commands, and /health's status and problems.
"""
from __future__ import annotations

import argparse
import json
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from fastapi.testclient import TestClient

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from backend.commands.serve import build  # noqa: E402
from backend.emulator.natnet_out import natnet_out  # noqa: E402
from backend.emulator.runner import Emulator  # noqa: E402
from backend.link.layout import load_link_config  # noqa: E402
from backend.natnet import protocol as P  # noqa: E402
from backend.natnet.config import FrameConversion, FrameSettings, load_natnet_config  # noqa: E402
from sim.flight import LOG_COLUMNS  # noqa: E402
from sim.guidance import waypoints as W  # noqa: E402

TOKEN = "bench-token-0123456789"
FORGE_HZ = 500.0


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--attack", choices=["foreign", "motive", "range"], default="foreign")
    ap.add_argument("--seconds", type=float, default=6.0)
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    natnet_port = free_port(socket.SOCK_DGRAM)
    uri = f"tcpip://127.0.0.1:{free_port()}"
    args = argparse.Namespace(settings=None, host=None, port=None, viser_port=None, data_dir=tmp / "data",
                              token=TOKEN, config=None, seed=0, speed=1.0, vehicle="qball", link=uri,
                              link_role="server", link_layout=None, link_peer=None, natnet=f"127.0.0.1:{natnet_port}",
                              natnet_config=None, natnet_body=None, natnet_multicast=None)
    state, app = build(args)
    state.session.start()
    link = load_link_config()
    out = natnet_out(f"127.0.0.1:{natnet_port}", load_natnet_config(), state.sim, LOG_COLUMNS, seed=2, rate_factor=1.0)
    emu = Emulator("client", uri, link, state.sim, seed=2, mocap_out=out).start()
    stop = threading.Event()
    threading.Thread(target=emu.run, kwargs={"stop": stop}, daemon=True).start()
    f = emu.onboard.flight
    auth = {"Authorization": f"Bearer {TOKEN}"}
    result = {"attack": a.attack}
    try:
        with TestClient(app) as c:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                tel = c.get("/api/status").json()["telemetry"] or {}
                m = (tel.get("link") or {}).get("mocap") or {}
                if tel.get("link", {}).get("connected") and m.get("trusted", m.get("tracked")):
                    break
                time.sleep(0.1)
            lease = c.post("/api/control/acquire", json={"operator": "bench"}, headers=auth).json()["lease"]
            h = {**auth, "X-Control-Lease": lease}
            c.post("/api/vehicle/arm", json={"mission": "hover"}, headers=h)
            c.post("/api/vehicle/takeoff", headers=h)
            while f.state not in (W.ST_HOVER, W.ST_CONT_HOVER) and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(1.0)
            start = f.x[:3].copy()

            def walk(t):
                s = min(t / 3.0, 1.0)
                return (start[0] + 0.3 - 2.4 * s, start[1] - 0.3 + 2.3 * s, start[2])

            def frame(k, pos_w):
                pos, quat = out.conversion.from_w(pos_w, (0.0, 0.0, 0.0))
                return P.FrameOfData(900_000 + k, [P.RigidBodySample(out.server.body.id, pos, quat)],
                                     timestamp_s=f.t)
            if a.attack == "foreign":
                sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sock.bind(("127.0.0.2", 0))
                target = state.session.vehicle.mocap._cmd.getsockname()
                send = lambda k, t: sock.sendto(P.encode_frame(frame(k, walk(t)), (4, 1)), target)  # noqa: E731
            elif a.attack == "motive":
                send = lambda k, t: out.server.publish(frame(k, walk(t)))  # noqa: E731
            else:
                out.conversion = FrameConversion(FrameSettings(w_from_optitrack=out.server.cfg.frame.w_from_optitrack,
                                                               origin_in_w_m=[-15.0, 0.0, 0.0]))
                send = lambda k, t: None  # noqa: E731
            k, t0, drift3 = 0, time.monotonic(), None
            while (t := time.monotonic() - t0) < a.seconds:
                send(k, t)
                k += 1
                if drift3 is None and t >= 3.0:
                    drift3 = float(np.hypot(*(f.x[:2] - start[:2])))
                time.sleep(max(0.0, t0 + k / FORGE_HZ - time.monotonic()))
            result.update(forged_frames=k if a.attack != "range" else 0, drift_3s_m=drift3,
                          drift_end_m=float(np.hypot(*(f.x[:2] - start[:2]))),
                          state_after_attack=W.STATE_NAMES[f.state] if hasattr(W, "STATE_NAMES") else f.state)
            hr = c.get("/health")
            land = c.post("/api/vehicle/land", headers=h)
            t1 = time.monotonic()
            while time.monotonic() - t1 < 10.0 and not (f.state == W.ST_LANDED and f.x[2] < 0.05):
                time.sleep(0.05)
            lh = state.session.vehicle.health()
            idle = f.sim.vehicle.pwm_min + 1e-9
            result.update(land_http=land.status_code, onboard_state=int(f.state),
                          onboard_landing_or_landed=f.state in (W.ST_LANDING, W.ST_LANDED),
                          onboard_land_reason=W.LAND_REASONS[int(f.fm[W.FM_LAND_REASON])],
                          height_m=round(float(f.x[2]), 3), motors_idle=bool(np.all(f.u <= idle)),
                          position_after_m=[round(float(v), 2) for v in f.x[:2]],
                          tx_invalid=lh.get("tx_invalid"), endpoint_tx_rejected=lh.get("tx_rejected"),
                          health_during=hr.status_code, health_status=hr.json().get("status"),
                          health_problems=hr.json().get("problems"))
    finally:
        stop.set()
        time.sleep(0.2)
        emu.close()
        state.session.stop()
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
