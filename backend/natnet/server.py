"""A NatNet server (Motive's streaming side) for `qball emulate --natnet-out`: the emulated vehicle's tracker.

It answers the command port as Motive does (NAT_CONNECT -> NAT_SERVERINFO,
NAT_REQUEST_MODELDEF -> NAT_MODELDEF with the one rigid body, NAT_KEEPALIVE
keeps a unicast client) on its own thread, and `publish()` sends a frame to
every unicast client heard from within `client_timeout_s` and, in multicast
mode, to the group's data port.  `publish` is a non-blocking UDP send: the
emulator's 200 Hz loop calls it directly.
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
    def __init__(self, host: str, command_port: int, cfg: NatNetConfig, multicast: bool | None = None):
        self.cfg = cfg
        em = cfg.emulator
        self.multicast = cfg.stream.multicast if multicast is None else bool(multicast)
        self.version: tuple[int, int] = tuple(em.natnet_version[:2])
        self.body = P.RigidBodyDescription(em.rigid_body_name, em.rigid_body_id)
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
        if msg == P.NAT_CONNECT:
            reply = self._info()
        elif msg == P.NAT_REQUEST_MODELDEF:
            reply = P.encode_model_definitions([self.body], self.version)
        elif msg not in (P.NAT_KEEPALIVE, P.NAT_DISCONNECT):
            reply = P.packet(P.NAT_UNRECOGNIZED_REQUEST)
        with self._lock:
            if msg == P.NAT_DISCONNECT:
                self.clients.pop(addr, None)
            elif not self.multicast:
                self.clients[addr] = time.monotonic()
        if reply is not None:
            self._sendto(reply, addr)

    def _sendto(self, data: bytes, addr) -> None:
        try:
            self._cmd.sendto(data, addr)
        except OSError:
            self.send_errors += 1

    def publish(self, frame: P.FrameOfData) -> None:
        """Send one frame to every live client (and the multicast group)."""
        data = P.encode_frame(frame, self.version)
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
        self.frames_sent += 1

    def health(self) -> dict:
        return {"port": self.port, "multicast": self.multicast, "clients": len(self.clients),
                "frames_sent": self.frames_sent, "send_errors": self.send_errors}
