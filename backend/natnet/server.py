"""A NatNet server (Motive's streaming side) for `qball emulate --natnet-out`: the emulated vehicle's tracker.

It answers the command port as Motive does (NAT_CONNECT -> NAT_SERVERINFO,
NAT_REQUEST_MODELDEF -> NAT_MODELDEF with its rigid bodies, NAT_KEEPALIVE
keeps a unicast client) on its own thread, and `publish()` sends a frame to
every unicast client heard from within `client_timeout_s` and, in multicast
mode, to the group's data port.  `publish` is a non-blocking UDP send: the
emulator's 200 Hz loop calls it directly.

One Motive streams every rigid body of the lab.  Another emulated vehicle on
this machine joins this server's stream with its own body (`NatNetJoin`,
`qball emulate --natnet-join HOST:PORT --natnet-body-id N`): it announces its
body description on the command port (a NAT_MODELDEF, which Motive itself never
receives) every `keepalive_s` and sends its frames there; the server adds the
body to its model list and passes each of its frames to the clients, as
Motive streams several bodies.  Only a loopback sender may join, with a body id
no one else serves (refused otherwise, counted in `health()`), and only its
own body's frames pass; a joined body silent for `client_timeout_s` leaves.
"""
from __future__ import annotations

import select
import socket
import threading
import time

from backend.natnet import protocol as P
from backend.natnet.config import NatNetConfig

SELECT_S = 0.05


class NatNetServer:
    def __init__(self, host: str, command_port: int, cfg: NatNetConfig, multicast: bool | None = None,
                 body: P.RigidBodyDescription | None = None):
        self.cfg = cfg
        em = cfg.emulator
        self.multicast = cfg.stream.multicast if multicast is None else bool(multicast)
        self.version: tuple[int, int] = tuple(em.natnet_version[:2])
        self.body = body or P.RigidBodyDescription(em.rigid_body_name, em.rigid_body_id)
        self.joined: dict[tuple, tuple[P.RigidBodyDescription, float]] = {}   # sender -> (its body, last heard)
        self.join_refused = 0
        self.last_join_refused = ""
        self.frames_passed = 0
        self._cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._cmd.bind((host, command_port))
        except OSError as e:
            self._cmd.close()
            raise OSError(f"NatNet command port {host}:{command_port}: {e.strerror or e}") from None
        self._cmd.setblocking(False)
        self._port = self._cmd.getsockname()[1]
        self._group = (cfg.stream.multicast_group, cfg.stream.data_port) if self.multicast else None
        if self._group:
            self._cmd.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
            ifc = cfg.stream.interface or (host if host not in ("", "0.0.0.0") else None)
            if ifc and ifc != "0.0.0.0":
                self._cmd.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(ifc))
        self.clients: dict[tuple, float] = {}      # unicast client address -> last heard (monotonic)
        self.frames_sent = 0
        self.send_errors = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="natnet-server", daemon=True)

    @property
    def port(self) -> int:
        return self._port

    def start(self) -> "NatNetServer":
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2)
        self._cmd.close()

    def _info(self) -> bytes:
        st = self.cfg.stream
        return P.encode_server_info(P.ServerInfo(self.cfg.emulator.server_name, (1, 0, 0, 0),
                                                 tuple(self.cfg.emulator.natnet_version), self.cfg.emulator.clock_hz,
                                                 st.data_port, self.multicast, st.multicast_group))

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._cmd], [], [], SELECT_S)
            except (OSError, ValueError):
                return
            if not ready:
                continue
            while True:
                try:
                    data, addr = self._cmd.recvfrom(65536)
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break        # a client's port closed (ICMP on loopback): it times out on its own
                self._request(data, addr)

    def _request(self, data: bytes, addr) -> None:
        try:
            msg, _ = P.split_header(data)
        except P.NatNetDecodeError:
            return
        reply = None
        if msg == P.NAT_MODELDEF:
            self._join(data, addr)
            return
        if msg == P.NAT_FRAMEOFDATA:
            self._pass(data, addr)
            return
        if msg == P.NAT_CONNECT:
            reply = self._info()
        elif msg == P.NAT_REQUEST_MODELDEF:
            reply = P.encode_model_definitions(self.bodies(), self.version)
        elif msg not in (P.NAT_KEEPALIVE, P.NAT_DISCONNECT):
            reply = P.packet(P.NAT_UNRECOGNIZED_REQUEST)
        with self._lock:
            if msg == P.NAT_DISCONNECT:
                self.clients.pop(addr, None)
            elif not self.multicast:
                self.clients[addr] = time.monotonic()
        if reply is not None:
            self._sendto(reply, addr)

    def bodies(self) -> list[P.RigidBodyDescription]:
        """This server's rigid body and those joined (live ones), by id."""
        now = time.monotonic()
        with self._lock:
            for addr, (_, heard) in list(self.joined.items()):
                if now - heard > self.cfg.emulator.client_timeout_s:
                    del self.joined[addr]
            return [self.body] + sorted((b for b, _ in self.joined.values()), key=lambda b: b.id)

    def _refuse(self, addr, why: str) -> None:
        self.join_refused += 1
        self.last_join_refused = f"{addr[0]}:{addr[1]}: {why}"

    def _join(self, data: bytes, addr) -> None:
        """A vehicle emulated on this machine announces its rigid body (answered with the model list)."""
        if not addr[0].startswith("127."):
            return self._refuse(addr, "only a vehicle on this machine may join")
        try:
            _, payload = P.split_header(data)
            defs = P.decode_model_definitions(payload, self.version).rigid_bodies
        except P.NatNetDecodeError as e:
            return self._refuse(addr, str(e))
        if len(defs) != 1:
            return self._refuse(addr, f"announces {len(defs)} rigid bodies, not one")
        body = defs[0]
        taken = [b for b in self.bodies() if b.id == body.id or b.name == body.name]
        with self._lock:
            mine = self.joined.get(addr)
            if taken and (mine is None or mine[0] != body):
                self._refuse(addr, f"rigid body {body.name} ({body.id}) is already streamed "
                                   f"(by {taken[0].name} ({taken[0].id}))")
            else:
                self.joined[addr] = (body, time.monotonic())
        self._sendto(P.encode_model_definitions(self.bodies(), self.version), addr)

    def _pass(self, data: bytes, addr) -> None:
        """A joined vehicle's frame: to every client, if it holds that vehicle's body only."""
        joined = self.joined.get(addr)
        if joined is None:
            return self._refuse(addr, "a frame from a sender that has not joined")
        try:
            _, payload = P.split_header(data)
            frame = P.decode_frame(payload, self.version)
        except P.NatNetDecodeError as e:
            return self._refuse(addr, str(e))
        if [b.id for b in frame.rigid_bodies] != [joined[0].id]:
            return self._refuse(addr, f"a frame of rigid bodies {[b.id for b in frame.rigid_bodies]}, "
                                      f"joined as {joined[0].id}")
        self._send_frame(data)
        self.frames_passed += 1

    def _sendto(self, data: bytes, addr) -> None:
        try:
            self._cmd.sendto(data, addr)
        except OSError:
            self.send_errors += 1

    def publish(self, frame: P.FrameOfData) -> None:
        """Send one frame to every live client (and the multicast group)."""
        self._send_frame(P.encode_frame(frame, self.version))
        self.frames_sent += 1

    def _send_frame(self, data: bytes) -> None:
        now = time.monotonic()
        timeout = self.cfg.emulator.client_timeout_s
        with self._lock:
            for addr, heard in list(self.clients.items()):
                if now - heard > timeout:
                    del self.clients[addr]
            targets = list(self.clients)
        if self._group:
            targets.append(self._group)
        for addr in targets:
            self._sendto(data, addr)

    def health(self) -> dict:
        return {"port": self.port, "multicast": self.multicast, "clients": len(self.clients),
                "frames_sent": self.frames_sent, "send_errors": self.send_errors,
                "rigid_bodies": {b.id: b.name for b in self.bodies()}, "frames_passed": self.frames_passed,
                "join_refused": self.join_refused, "last_join_refused": self.last_join_refused}


class NatNetJoin:
    """Another emulated vehicle's rigid body in a `NatNetServer`'s stream (on this machine): what `MocapOut`
    publishes through, as it does through a server of its own.  Non-blocking: it announces its body every
    `keepalive_s` from `publish` and reads the server's answer there (no thread)."""

    def __init__(self, host: str, command_port: int, cfg: NatNetConfig, body: P.RigidBodyDescription):
        self.cfg, self.body = cfg, body
        self.version: tuple[int, int] = tuple(cfg.emulator.natnet_version[:2])
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.server = (socket.gethostbyname(host), int(command_port))
            self._sock.bind((self.server[0], 0))
        except OSError as e:
            self._sock.close()
            raise OSError(f"--natnet-join {host}:{command_port}: {e.strerror or e}") from None
        self._sock.setblocking(False)
        self._announce = P.encode_model_definitions([body], self.version)
        self._next_announce = 0.0
        self.accepted = False
        self.streamed_bodies: dict[int, str] = {}
        self.frames_sent = 0
        self.send_errors = 0

    @property
    def port(self) -> int:
        return self.server[1]

    def start(self) -> "NatNetJoin":
        return self

    def _sendto(self, data: bytes) -> None:
        try:
            self._sock.sendto(data, self.server)
        except OSError:
            self.send_errors += 1

    def publish(self, frame: P.FrameOfData) -> None:
        now = time.monotonic()
        while True:                              # the server's answers: is the body in its list
            try:
                data, addr = self._sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break                            # nothing listens there (yet): announced again
            if addr != self.server:
                continue
            try:
                msg, payload = P.split_header(data)
                if msg == P.NAT_MODELDEF:
                    bodies = P.decode_model_definitions(payload, self.version).rigid_bodies
                    self.streamed_bodies = {b.id: b.name for b in bodies}
                    self.accepted = self.body in bodies
            except P.NatNetDecodeError:
                pass
        if now >= self._next_announce:
            self._sendto(self._announce)
            self._next_announce = now + self.cfg.stream.keepalive_s
        if self.accepted:
            self._sendto(P.encode_frame(frame, self.version))
            self.frames_sent += 1

    def close(self) -> None:
        self._sock.close()

    def health(self) -> dict:
        return {"joined": f"{self.server[0]}:{self.server[1]}", "accepted": self.accepted,
                "rigid_bodies": self.streamed_bodies, "frames_sent": self.frames_sent,
                "send_errors": self.send_errors}
