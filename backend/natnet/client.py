"""The ground station's Optitrack input: a NatNet client on its own thread, the newest pose of each vehicle's rigid
body in W.

One client per lab (one Motive server): each vehicle reads its own rigid body through a `RigidBodyFeed`
(`client.feed(body)`: its own queue, latest sample, age and health; its vehicle's gate and failsafe stay
its own), all fed from the one stream.  The client itself is the feed of the body it was made for, so a
one-vehicle station hands it to its vehicle as before.

It connects to Motive's command port (NAT_CONNECT, then the model definitions
to resolve a rigid body named in the config), and receives frames either
unicast on that same socket (kept alive every `keepalive_s`) or on the
multicast group's data port.  Each frame's rigid body of each feed is converted to W
(backend/natnet/config.py) and kept as that feed's latest sample with its
arrival time; a control loop only ever reads that (`latest()`), never a socket.

Only Motive's datagrams are taken: the sockets are bound to the configured
local address (by default the one that routes to Motive, never every
interface), and a datagram whose source is not Motive's address (unicast: its
command or data port; multicast: the group's data port, joined on that
address, from Motive's address) is dropped and counted (`rejected_source`,
with the last sender in `last_rejected_source`), whatever it holds.  Frames
that pass are queued for the station's loop (`drain()`), which judges each
one's plausibility (backend/natnet/gate.py) before flying on it.

Loss is judged by the reader from `age_s` (time since the last *valid* frame
arrived): the ground station's state machine lands when it exceeds its
motion-capture timeout (configs/guidance/waypoint_fsm.yaml).  Latency is
Motive's own, exposure to transmit, from the frame's clock stamps (NatNet 3.0
and later); the network's share is in the age.
"""
from __future__ import annotations

import collections
import math
import select
import socket
import threading
import time
from dataclasses import dataclass

import numpy as np

from backend.natnet import protocol as P
from backend.natnet.config import FrameConversion, NatNetConfig

RECV_BYTES = 65536
SELECT_S = 0.05
RATE_WINDOW = 50          # frames over which the arrival rate is measured
QUEUE_FRAMES = 256        # frames kept for the loop between two of its ticks (more: the oldest are dropped)


@dataclass(frozen=True)
class MocapSample:
    """The chosen rigid body in one frame: W position (m), Euler angles (rad), tracked or not, when it arrived."""

    position_w: np.ndarray
    euler: tuple[float, float, float]
    valid: bool
    arrived_s: float          # time.monotonic() at arrival
    frame: int
    stamp_s: float            # Motive's own timestamp of the frame, s
    latency_s: float | None   # Motive's exposure-to-transmit latency, None before NatNet 3.0
    mean_error_m: float


class NatNetError(OSError):
    """The NatNet client cannot open its sockets (the message names the address and the reason)."""


class RigidBodyFeed:
    """One rigid body of the lab's stream, as one vehicle reads it: `latest()`, `drain()`, `age_s()`, `health()`
    and `cfg`.  Its samples, queue and counters are its own; the sockets and the thread are the client's.
    `close()` lets the body go; the client closes with the last of its feeds."""

    def __init__(self, client: "NatNetClient", body: int | str):
        self.client = client
        self.body = body
        self.body_id: int | None = body if isinstance(body, int) else None
        self._latest: MocapSample | None = None
        self._last_valid: MocapSample | None = None
        self._arrivals: collections.deque = collections.deque(maxlen=RATE_WINDOW)
        self._queue: collections.deque = collections.deque(maxlen=QUEUE_FRAMES)
        self.frames_without_body = 0     # the stream's frames without this body (a joined emulator's hold one each)
        self.closed = False

    @property
    def cfg(self) -> NatNetConfig:
        return self.client.cfg

    @property
    def server(self) -> tuple[str, int]:
        return self.client.server

    def start(self) -> "RigidBodyFeed":
        self.client.start()
        return self

    def close(self) -> None:
        self.closed = True
        self.client._released()

    def latest(self) -> MocapSample | None:
        """The newest valid sample of the rigid body, or None before the first."""
        return self._last_valid

    def drain(self) -> list[MocapSample]:
        """The samples of the rigid body (tracked or not) that arrived since the last call, oldest first."""
        out = []
        q = self._queue
        while q:
            out.append(q.popleft())
        return out

    def age_s(self, now: float | None = None) -> float:
        """Wall seconds since the last valid sample arrived (inf before the first)."""
        s = self._last_valid
        return math.inf if s is None else (time.monotonic() if now is None else now) - s.arrived_s

    def health(self) -> dict:
        c = self.client
        info = c.server_info
        a = list(self._arrivals)
        rate = (len(a) - 1) / (a[-1] - a[0]) if len(a) >= 2 and a[-1] > a[0] else None
        latest, valid = self._latest, self._last_valid
        age = self.age_s()
        problem = ""
        if info is None:
            problem = f"no answer from Motive at {c.server[0]}:{c.server[1]}"
        elif self.body_id is None:
            have = ", ".join(f"{n or '?'} ({i})" for i, n in sorted(c.bodies_seen.items())) or "none"
            problem = f"rigid body '{self.body}' is not in Motive's model list (have: {have})"
        elif latest is None:
            problem = f"no frame with rigid body {self.body_id}"
        elif not latest.valid:
            problem = f"rigid body {self.body_id} not tracked"
        return {"server": f"{c.server[0]}:{c.server[1]}", "multicast": c.multicast,
                "server_name": info.name if info else None,
                "natnet_version": ".".join(str(v) for v in info.natnet_version) if info else None,
                "rigid_body": self.body, "rigid_body_id": self.body_id, "bodies_read": len(c.feeds),
                "frames": c.frames, "frames_without_body": self.frames_without_body,
                "decode_errors": c.decode_errors, "last_error": c.last_error,
                "local_address": c.local_ip, "rejected_source": c.rejected_source,
                "last_rejected_source": c.last_rejected_source,
                "source_rejected_recently": time.monotonic() - c._rejected_source_at
                <= c.cfg.plausibility.report_hold_s,
                "tracked": bool(latest is not None and latest.valid),
                "age_s": None if math.isinf(age) else age, "rate_hz": rate,
                "latency_s": valid.latency_s if valid else None,
                "mean_error_m": valid.mean_error_m if valid else None, "problem": problem}

    def _resolve(self, bodies: list) -> None:
        if isinstance(self.body, str):
            match = [b.id for b in bodies if b.name == self.body]
            self.body_id = match[0] if match else None

    def _take(self, frame: P.FrameOfData, arrived_s: float, clock_hz: int, conversion: FrameConversion) -> None:
        rb = next((b for b in frame.rigid_bodies if b.id == self.body_id), None)
        if rb is None:
            self.frames_without_body += 1
            return
        self._arrivals.append(arrived_s)
        valid = rb.tracking_valid and all(math.isfinite(v) for v in (*rb.position, *rb.quaternion))
        latency = None
        if clock_hz and frame.stamp_transmit >= frame.stamp_mid_exposure > 0:
            latency = (frame.stamp_transmit - frame.stamp_mid_exposure) / clock_hz
        try:
            pos, euler = conversion.to_w(rb.position, rb.quaternion) if valid else (np.full(3, math.nan),
                                                                                   (math.nan,) * 3)
        except ValueError:               # a zero quaternion: not a pose
            valid, pos, euler = False, np.full(3, math.nan), (math.nan,) * 3
        sample = MocapSample(pos, tuple(float(e) for e in euler), valid, arrived_s, frame.frame,
                             float(frame.timestamp_s), latency, float(rb.mean_error_m))
        self._latest = sample
        self._queue.append(sample)
        if valid:
            self._last_valid = sample


class NatNetClient:
    """The lab's stream.  `rigid_body` (default: the config's) is the body the client itself reads (it is that
    body's feed: `latest()`, `drain()`, ...); `feed(body)` reads another of the same stream."""

    def __init__(self, server_host: str, cfg: NatNetConfig, command_port: int | None = None,
                 rigid_body: int | str | None = None, multicast: bool | None = None):
        self.cfg = cfg
        self.server = (server_host, cfg.stream.command_port if command_port is None else int(command_port))
        self.multicast = cfg.stream.multicast if multicast is None else bool(multicast)
        self.conversion = FrameConversion(cfg.frame)
        self.version: tuple[int, int] = tuple(cfg.stream.natnet_version[:2])
        self.server_info: P.ServerInfo | None = None
        self.bodies_seen: dict[int, str] = {}
        self.own = RigidBodyFeed(self, cfg.rigid_body if rigid_body is None else rigid_body)
        self.feeds: list[RigidBodyFeed] = [self.own]
        self.frames = 0
        self.decode_errors = 0
        self.last_error = ""
        self.rejected_source = 0
        self.last_rejected_source = ""
        self._rejected_source_at = -math.inf
        self._stop = threading.Event()
        self._closed = False
        try:
            self.server_ip = socket.gethostbyname(server_host)
            self.local_ip = cfg.stream.interface or _route_to(self.server_ip, self.server[1])
            self._cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._cmd.bind((self.local_ip, 0))
            self._cmd.setblocking(False)
            self._data = self._multicast_socket() if self.multicast else None
        except OSError as e:
            raise NatNetError(f"NatNet client for {server_host}:{self.server[1]}: {e.strerror or e}") from None
        self._thread = threading.Thread(target=self._run, name="natnet-client", daemon=True)

    def feed(self, body: int | str) -> RigidBodyFeed:
        """The feed of rigid body `body` (streaming id or Motive name) from this stream: the same object for the
        same body.  Call before `start()`."""
        for f in self.feeds:
            if f.body == body:
                return f
        f = RigidBodyFeed(self, body)
        if self.bodies_seen:
            f._resolve([P.RigidBodyDescription(n, i) for i, n in self.bodies_seen.items() if n])
        self.feeds.append(f)
        return f

    # the client as the feed of its own body (a one-vehicle station, the tests)
    body = property(lambda self: self.own.body)
    body_id = property(lambda self: self.own.body_id)
    frames_without_body = property(lambda self: self.own.frames_without_body)

    def latest(self) -> MocapSample | None:
        return self.own.latest()

    def drain(self) -> list[MocapSample]:
        return self.own.drain()

    def age_s(self, now: float | None = None) -> float:
        return self.own.age_s(now)

    def health(self) -> dict:
        return self.own.health()

    def _multicast_socket(self) -> socket.socket:
        st = self.cfg.stream
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        # bound to the group's address: only datagrams sent to the group arrive, not unicast to the port
        s.bind((st.multicast_group, st.data_port))
        s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                     socket.inet_aton(st.multicast_group) + socket.inet_aton(self.local_ip))
        s.setblocking(False)
        return s

    # ------------------------------------------------------------ lifecycle
    def start(self) -> "NatNetClient":
        if not self._thread.is_alive() and not self._stop.is_set():
            self._thread.start()
        return self

    def _released(self) -> None:
        """A feed let its body go: the client closes once every feed it handed out has."""
        if all(f.closed for f in self.feeds):
            self.close()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2)
        for s in (self._cmd, self._data):
            if s is not None:
                s.close()

    # ------------------------------------------------------------ the thread
    def _send(self, message_id: int, payload: bytes = b"") -> None:
        try:
            self._cmd.sendto(P.packet(message_id, payload) if message_id != P.NAT_CONNECT
                             else P.encode_connect(tuple(self.cfg.stream.natnet_version)), self.server)
        except OSError as e:       # no route yet (network down): retried at the next keep-alive
            self.last_error = f"send to {self.server[0]}:{self.server[1]}: {e.strerror or e}"

    def _run(self) -> None:
        next_ping = 0.0
        socks = [s for s in (self._cmd, self._data) if s is not None]
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_ping:
                # until Motive answers: connect; then keep the unicast stream alive, and ask for the
                # model list while the body's name is unresolved (a body added in Motive later is found)
                if self.server_info is None:
                    self._send(P.NAT_CONNECT)
                elif not self.multicast:
                    self._send(P.NAT_KEEPALIVE)
                if self.server_info is None or any(f.body_id is None for f in self.feeds):
                    self._send(P.NAT_REQUEST_MODELDEF)
                next_ping = now + self.cfg.stream.keepalive_s
            try:
                ready, _, _ = select.select(socks, [], [], SELECT_S)
            except (OSError, ValueError):
                return                  # closed
            for s in ready:
                while True:
                    try:
                        data, addr = s.recvfrom(RECV_BYTES)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError as e:
                        # e.g. ICMP port unreachable on loopback while nothing listens: keep trying
                        self.last_error = f"receive: {e.strerror or e}"
                        break
                    if not self._trusted(addr, s is self._data):
                        self.rejected_source += 1
                        self.last_rejected_source = f"{addr[0]}:{addr[1]}"
                        self._rejected_source_at = time.monotonic()
                        continue
                    self.handle(data, time.monotonic())

    def _trusted(self, addr, multicast: bool) -> bool:
        """A datagram from Motive: its address, and (unicast) its command or data port."""
        if addr[0] != self.server_ip:
            return False
        return multicast or addr[1] in (self.server[1], self.cfg.stream.data_port)

    def handle(self, packet: bytes, arrived_s: float) -> None:
        """One datagram from Motive (the thread calls this; tests may feed packets directly)."""
        try:
            msg, payload = P.split_header(packet)
            if msg == P.NAT_FRAMEOFDATA:
                self._frame(P.decode_frame(payload, self.version), arrived_s)
            elif msg == P.NAT_SERVERINFO:
                info = P.decode_server_info(payload)
                self.server_info = info
                self.version = tuple(info.natnet_version[:2])
            elif msg == P.NAT_MODELDEF:
                self._models(P.decode_model_definitions(payload, self.version))
        except P.NatNetDecodeError as e:
            self.decode_errors += 1
            self.last_error = str(e)

    def _models(self, defs: P.ModelDefinitions) -> None:
        self.bodies_seen = {b.id: b.name for b in defs.rigid_bodies}
        for f in self.feeds:
            f._resolve(defs.rigid_bodies)

    def _frame(self, frame: P.FrameOfData, arrived_s: float) -> None:
        self.frames += 1
        for b in frame.rigid_bodies:
            self.bodies_seen.setdefault(b.id, "")
        clock = self.server_info.clock_hz if self.server_info else 0
        for f in self.feeds:
            f._take(frame, arrived_s, clock, self.conversion)


def _route_to(ip: str, port: int) -> str:
    """The local address this machine sends to ip from (the interface that reaches Motive)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.connect((ip, port or 1))
        return s.getsockname()[0]
