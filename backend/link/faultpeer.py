"""A raw, scripted stream peer for fault injection (tests and manual checks).

It speaks the wire directly (plain sockets, fixed-size float64 messages, a
codec's byte order) so it can also break it: half messages, wrong sizes, NaN,
silence, bursts, a second client, a hard reset.  Everything is blocking with
explicit timeouts; it is a test tool, not for the 200 Hz loop.
"""
from __future__ import annotations

import socket
import struct
import threading
import time

import numpy as np

from backend.link.layout import Codec

# a plausible vehicle sitting on the floor, by telemetry field name (recording units)
_REST = {"pwm1": 0.05, "pwm2": 0.05, "pwm3": 0.05, "pwm4": 0.05, "acc_z": 9.81, "battery_v": 12.0,
         "sonar": 0.15, "flag_mocap_lost": 0.0, "mocap_valid": 1.0}


def telemetry(codec: Codec, t: float = 0.0, **fields) -> np.ndarray:
    """A plausible telemetry vector: the vehicle at rest at the origin, time t, with fields overridden."""
    v = np.array([_REST.get(n, 0.0) for n in codec.names])
    if "t" in codec.index:
        v[codec.index["t"]] = t
    for k, x in fields.items():
        v[codec.index[k]] = x
    return v


class RawPeer:
    """One TCP connection (connect to a server, or accepted by `RawServer`)."""

    def __init__(self, sock: socket.socket, timeout_s: float):
        self.sock = sock
        self.sock.settimeout(timeout_s)
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    @classmethod
    def connect(cls, port: int, host: str = "127.0.0.1", timeout_s: float = 5.0) -> "RawPeer":
        return cls(socket.create_connection((host, port), timeout=timeout_s), timeout_s)

    def send(self, codec: Codec, values) -> None:
        self.sock.sendall(codec.encode(np.asarray(values, float)))

    def send_raw(self, data: bytes) -> None:
        self.sock.sendall(data)

    def send_values(self, values, byte_order: str = "little") -> None:
        """Any number of float64 values, whatever the layout says (for size mismatches)."""
        self.sock.sendall(np.asarray(values, float).astype("<f8" if byte_order == "little" else ">f8").tobytes())

    def recv_exact(self, n: int) -> bytes:
        """n bytes, or raise (socket.timeout, ConnectionError)."""
        out = bytearray()
        while len(out) < n:
            chunk = self.sock.recv(n - len(out))
            if not chunk:
                raise ConnectionError(f"peer closed after {len(out)} of {n} bytes")
            out += chunk
        return bytes(out)

    def recv_message(self, codec: Codec) -> np.ndarray:
        return codec.decode(self.recv_exact(codec.size))

    @classmethod
    def refused(cls, port: int, host: str = "127.0.0.1", timeout_s: float = 5.0) -> bool:
        """Connect and report whether the server refused this client (reset at connect or just after)."""
        try:
            peer = cls.connect(port, host, timeout_s)
        except (ConnectionResetError, ConnectionRefusedError, BrokenPipeError):
            return True
        except OSError as e:                 # e.g. setsockopt on a socket the reset already killed
            return "reset" in str(e).lower() or "invalid" in str(e).lower()
        try:
            return peer.is_refused()
        finally:
            peer.close()

    def is_refused(self) -> bool:
        """True when the other end reset or closed this connection (a refused second client)."""
        try:
            return self.sock.recv(1) == b""
        except (ConnectionResetError, BrokenPipeError):
            return True
        except socket.timeout:
            return False

    def reset(self) -> None:
        """Close with a TCP reset (the connection 'lost', not closed politely)."""
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        self.sock.close()

    def close(self) -> None:
        self.sock.close()


class RawServer:
    """A listening socket on a free loopback port (port 0) that hands out `RawPeer`s."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, timeout_s: float = 5.0):
        self.timeout_s = timeout_s
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind((host, port))
        self.sock.listen(4)
        self.sock.settimeout(timeout_s)
        self.port = self.sock.getsockname()[1]

    def accept(self) -> RawPeer:
        s, _ = self.sock.accept()
        return RawPeer(s, self.timeout_s)

    def close(self) -> None:
        self.sock.close()


def free_port(host: str = "127.0.0.1") -> int:
    """A port nothing listens on right now (bound to port 0, then released): connecting gets refused."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]



class Feeder:
    """Sends messages from a thread: rate_hz on average, in bursts of `burst` back-to-back messages.

    make(k) gives message k (default: `telemetry(codec, t=k*dt)`), encode turns it into bytes
    (default: the codec's; a test passes another to break the layout).  Stops on `stop()` or when
    the connection breaks (`error` says why).
    """

    def __init__(self, peer: RawPeer, codec: Codec, rate_hz: float = 200.0, burst: int = 1, make=None,
                 dt: float = 0.005, start_k: int = 0, encode=None):
        self.peer, self.codec, self.burst = peer, codec, burst
        self.encode = encode or codec.encode
        self.period = burst / rate_hz
        self.make = make or (lambda k: telemetry(codec, t=k * dt))
        self.k = start_k
        self.error = ""
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="feeder", daemon=True)

    def start(self) -> "Feeder":
        self._thread.start()
        return self

    def _run(self) -> None:
        deadline = time.monotonic()
        while not self._stop.is_set():
            try:
                self.peer.send_raw(b"".join(self.encode(self.make(self.k + i)) for i in range(self.burst)))
            except OSError as e:
                self.error = str(e)
                return
            self.k += self.burst
            deadline += self.period
            self._stop.wait(max(0.0, deadline - time.monotonic()))

    def stop(self) -> int:
        """Stop; the number of messages sent."""
        self._stop.set()
        self._thread.join(5.0)
        return self.k
