"""One end of a QuaRC stream over TCP: server or client role, fixed-size messages, reconnects.

A QuaRC stream (link.md) is a plain TCP connection carrying fixed-size
messages of float64 with no header and no framing: the receiver cuts the byte
stream every `Codec.size` bytes.  `StreamEndpoint` runs that in its own I/O
thread so the caller (the 200 Hz loop of the server or of the emulator) only
ever calls non-blocking methods:

- `set_tx(values)`: periodic mode, the latest vector is sent at `tx_rate_hz`
  by the I/O thread (the ground station's commands), for at most
  `tx_max_age_s` after it was set: a caller that stops setting (a stalled or
  dead loop, a command it could not encode) is never covered by resending
  its last command, so the vehicle's watchdog sees the silence and lands.
  A safety command (`safety=True`: land or abort) is the exception: it is
  sent at once, ahead of every queued message (a partly sent one is
  finished first, so the stream stays aligned), and kept being sent;
- `send(values)`: queued mode, one message now (the emulator's telemetry, one
  per control period);
- `latest()`: the newest accepted message, its sequence number and the
  monotonic time it arrived.

Roles: the server listens and accepts **one client at a time**; a second
client is refused (accepted and closed at once with a TCP reset, counted and
logged); a vehicle that reconnects while its old connection is still open
(power-cycled without a FIN) gets in once the silent old one is dropped after
`peer_idle_timeout_s`.  A server binds exactly where its URI says: `localhost`
is the loopback interface (unlike QuaRC, which listens on every interface for
it: the first machine on the network to connect would become "the vehicle");
the Qball over Wi-Fi needs the host's lab address or 0.0.0.0 in the URI, and
then `peer` (the vehicle's address) so that no other machine is taken for it.
A client of another address is refused like a second client.  The client connects, and after any failure or
loss reconnects with exponential backoff (reset once a connection has
delivered a valid message, so a server that keeps hanging up is not hammered).

Faults and what is done (each counted in `health()` and logged in `events`):
- refused / unreachable / timed-out connect: backoff and retry (client);
- connection lost, possibly mid-message: the partial message is discarded,
  counted (`rx_partial_dropped`, `rx_bytes_dropped`), never decoded;
- a peer silent for `peer_idle_timeout_s` (e.g. half a message then nothing):
  dropped, so the server is free for a reconnecting vehicle;
- implausible values (NaN where not allowed, outside the field's limits): the
  whole message is rejected and counted, `latest()` keeps the previous one;
- a layout mismatch (the peer's message is not `size` bytes, or another byte
  order): a sustained pattern, judged over a full window of messages: most of
  them implausible in several fields at once (one sensor failing, e.g. NaN
  sonar, is a bad message rejected alone, not a mismatch), or the stream
  keeps pausing with part of a message pending.  Then every message is
  rejected and `layout_mismatch` is reported with the reason, until
  `mismatch_clear_messages` plausible messages in a row arrive (a verdict on
  the alignment: a full window of them): the verdict clears itself, and a
  short glitch of a few sensors costs only the messages it touched and those.

Wall-clock time is `time.monotonic()`; `rate_factor` k (faster-than-real-time
tests) multiplies the periodic send rate; the owner scales its watchdog.
"""
from __future__ import annotations

import errno
import math
import os
import selectors
import socket
import struct
import threading
import time
from collections import Counter, deque
from typing import Callable

import numpy as np

from backend.link.layout import Codec, LinkTiming
from backend.link.uri import StreamUri, parse_uri

ROLES = ("server", "client")
LISTEN_BACKLOG = 2          # one client plus one to refuse; more wait in the kernel's queue
RECV_BYTES = 65536          # one recv() reads at most this much (hundreds of messages)
EVENT_LOG_LENGTH = 200      # the last events kept for the operator
LOOPBACK = "127.0.0.1"      # a server URI on "localhost" listens here only
_WAKE = b"w"


class LinkError(OSError):
    """An endpoint that cannot start (e.g. the port is taken); the message says which and why."""


def _norm(addr: str) -> str:
    return addr.removeprefix("::ffff:").lower()


def _resolve(peer: str) -> set[str]:
    """The addresses of the configured vehicle (a name may have several)."""
    try:
        return {_norm(i[4][0]) for i in socket.getaddrinfo(peer, None, socket.AF_UNSPEC, socket.SOCK_STREAM)}
    except OSError as e:
        raise LinkError(f"vehicle address '{peer}' does not resolve: {_errtext(e)}") from None


def _errtext(err: int | BaseException) -> str:
    if isinstance(err, BaseException):
        return getattr(err, "strerror", None) or str(err) or type(err).__name__
    return os.strerror(err)


class StreamEndpoint:
    """See the module docstring.  Thread-safe; all blocking work happens in the I/O thread."""

    def __init__(self, role: str, uri: StreamUri | str, rx: Codec, tx: Codec, timing: LinkTiming,
                 tx_rate_hz: float | None = None, name: str = "link",
                 clock: Callable[[], float] = time.monotonic, peer: str | None = None,
                 tx_max_age_s: float | None = None):
        if role not in ROLES:
            raise ValueError(f"role must be one of {ROLES}, got '{role}'")
        self.role = role
        self.uri = parse_uri(uri, allow_port_zero=role == "server") if isinstance(uri, str) else uri
        self.rx, self.tx, self.timing, self.name, self.clock = rx, tx, timing, name, clock
        self.peer = peer
        self._peer_addrs = _resolve(peer) if peer else None
        self.tx_period = None if tx_rate_hz is None else 1.0 / tx_rate_hz
        self.tx_max_age_s = tx_max_age_s
        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._sel = selectors.DefaultSelector()
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._sel.register(self._wake_r, selectors.EVENT_READ, "wake")
        self._listener: socket.socket | None = None
        self._conn: socket.socket | None = None
        self._peer = ""
        self._connecting: socket.socket | None = None
        self._connect_deadline = 0.0
        self._next_attempt = 0.0
        self._backoff = timing.backoff_initial_s
        self._buf = bytearray()
        self._out = bytearray()
        self._write_interest = False
        self._broken: str | None = None
        self._last_bytes_at = 0.0
        self._conn_accepted = 0
        self._window: deque[bool] = deque(maxlen=timing.mismatch_window)
        self._bad_fields: deque[int] = deque(maxlen=timing.mismatch_window)
        self._good_run = 0
        self._quiet: deque[bool] = deque(maxlen=timing.mismatch_window)
        self._mismatch: str | None = None
        self._mismatch_on_values = False     # judged on implausible values (else: on the stream's alignment)
        # (message, when it was set, a safety command): published in one assignment (see _rx)
        self._tx: tuple[bytes, float, bool] | None = None
        self._next_send = 0.0
        self._latest: np.ndarray | None = None
        self._latest_at: float | None = None
        self._seq = 0
        # what latest() returns, published in one assignment: the caller's loop may run at real-time
        # priority and must never wait on a lock this endpoint's I/O thread holds while preempted
        self._rx: tuple[int, np.ndarray | None, float | None] = (0, None, None)
        self._thread: threading.Thread | None = None
        self.events: deque[tuple[float, str]] = deque(maxlen=EVENT_LOG_LENGTH)
        self.c = Counter()            # counters, see health()
        self.reject_fields = Counter()
        self.last_error = ""
        self.last_reject = ""
        self.bound: tuple[str, int] | None = None

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> "StreamEndpoint":
        """Listen (server: now, so a taken port fails here) and start the I/O thread."""
        if self.role == "server":
            host = LOOPBACK if self.uri.host == "localhost" else self.uri.host
            try:
                infos = socket.getaddrinfo(host, self.uri.port, socket.AF_UNSPEC, socket.SOCK_STREAM,
                                           0, socket.AI_PASSIVE)
                fam, typ, proto, _, addr = infos[0]
                s = socket.socket(fam, typ, proto)
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                s.bind(addr)
                s.listen(LISTEN_BACKLOG)
            except OSError as e:
                raise LinkError(f"cannot listen on {self.uri}: {_errtext(e)}") from None
            s.setblocking(False)
            self._listener = s
            self.bound = s.getsockname()[:2]
            self._sel.register(s, selectors.EVENT_READ, "listen")
            self._event(f"listening on {self.uri} (port {self.bound[1]})")
        self._thread = threading.Thread(target=self._run, name=f"{self.name}-io", daemon=True)
        self._thread.start()
        return self

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the I/O thread and close every socket (idempotent)."""
        self._stop.set()
        if self._thread is None:             # never started (e.g. the listen failed): nothing runs
            if self._sel.get_map() is not None:
                self._shutdown()
            return
        self._wake()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout_s)

    @property
    def port(self) -> int:
        return self.bound[1] if self.bound else self.uri.port

    @property
    def connected(self) -> bool:
        return self._conn is not None

    # ------------------------------------------------------------------ caller side (non-blocking)
    def set_tx(self, values: np.ndarray, safety: bool = False) -> bool:
        """Periodic mode: the vector sent from now on at tx_rate_hz (at most tx_max_age_s unless safety).

        False (and counted) if implausible: then nothing is sent any more (never the previous vector).
        A safety vector (land, abort) goes out now, ahead of every queued message."""
        data = self._encode_checked(values)
        if data is None:
            self._tx = None
            return False
        self._tx = (data, self.clock(), bool(safety))     # one assignment, no lock (see _rx)
        if safety:
            with self._lock:
                # whole messages still queued are older commands: the safety command goes before them
                head = len(self._out) % self.tx.size
                dropped = (len(self._out) - head) // self.tx.size
                if dropped:
                    del self._out[head:]
                    self.c["tx_superseded_by_safety"] += dropped
                self.c["tx_safety"] += 1
            self._next_send = self.clock()
            self._wake()
        return True

    def send(self, values: np.ndarray) -> bool:
        """Queued mode: send one message now.  False if not connected, implausible, or the buffer is full."""
        data = self._encode_checked(values)
        if data is None:
            return False
        return self._send_bytes(data)

    def latest(self) -> tuple[int, np.ndarray | None, float | None]:
        """(sequence number, newest accepted message or None, its arrival time)."""
        return self._rx

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float, poll_s: float = 0.005) -> bool:
        """Wait until predicate() holds (re-checked on every link event and every poll_s); False at timeout."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(min(left, poll_s))
        return True

    def health(self) -> dict:
        with self._lock:
            h = {k: int(v) for k, v in self.c.items()}
            for k in ("tx_messages", "tx_bytes", "tx_dropped", "tx_rejected", "tx_stale_withheld", "tx_safety",
                      "tx_superseded_by_safety", "rx_bytes", "rx_messages",
                      "rx_accepted", "rx_rejected", "rx_partial_dropped", "rx_bytes_dropped", "connects",
                      "reconnects", "disconnects", "connect_failures", "refused_clients", "idle_disconnects",
                      "layout_mismatches", "mismatch_cleared", "refused_peers"):
                h.setdefault(k, 0)
            now = self.clock()
            h.update(role=self.role, uri=str(self.uri), port=self.port, connected=self._conn is not None,
                     peer=self._peer, last_rx_age_s=(now - self._latest_at) if self._latest_at is not None else None,
                     layout_mismatch=self._mismatch is not None, mismatch_reason=self._mismatch or "",
                     backoff_s=self._backoff, last_error=self.last_error, last_reject=self.last_reject,
                     rejected_fields=dict(self.reject_fields), rx_pending_bytes=len(self._buf),
                     io_thread_alive=bool(self._thread and self._thread.is_alive()),
                     events=[f"{t:.3f} {e}" for t, e in list(self.events)[-10:]])
        return h

    # ------------------------------------------------------------------ internals shared by both sides
    def _event(self, text: str, error: bool = False) -> None:
        with self._cond:
            self.events.append((self.clock(), text))
            if error:
                self.last_error = text
            self._cond.notify_all()

    def _wake(self) -> None:
        try:
            self._wake_w.send(_WAKE)
        except (BlockingIOError, OSError):
            pass  # already a wake pending, or closing

    def _encode_checked(self, values) -> bytes | None:
        v = np.asarray(values, float)
        bad = self.tx.first_bad(v)
        if bad >= 0:
            with self._lock:
                self.c["tx_rejected"] += 1
                self.last_reject = "tx " + self.tx.describe_bad(v, bad)
            return None
        return self.tx.encode(v)

    def _send_bytes(self, data: bytes) -> bool:
        with self._lock:
            conn = self._conn
            if conn is None or self._broken:
                self.c["tx_dropped"] += 1
                return False
            if self._out:
                if len(self._out) + len(data) > self.timing.tx_buffer_messages * self.tx.size:
                    self.c["tx_dropped"] += 1
                    return False
                self._out += data
                self.c["tx_messages"] += 1
                return True
            try:
                n = conn.send(data)
            except BlockingIOError:
                n = 0
            except OSError as e:
                # the I/O thread owns the socket: flag it and let it close and reconnect
                self._broken = f"send failed: {_errtext(e)}"
                self.c["tx_dropped"] += 1
                self._wake()
                return False
            self.c["tx_bytes"] += n
            self.c["tx_messages"] += 1
            if n < len(data):
                self._out += data[n:]     # the rest of this message goes first when the socket drains
                self._wake()
            return True

    # ------------------------------------------------------------------ I/O thread
    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                now = self.clock()
                if self.role == "client" and self._conn is None and self._connecting is None \
                        and now >= self._next_attempt:
                    self._start_connect(now)
                self._update_write_interest()
                for key, mask in self._sel.select(self._timeout(self.clock())):
                    tag = key.data
                    if tag == "wake":
                        try:
                            while self._wake_r.recv(RECV_BYTES):
                                pass
                        except BlockingIOError:
                            pass
                    elif tag == "listen":
                        self._accept()
                    elif tag == "connecting":
                        self._finish_connect()
                    elif tag == "conn" and key.fileobj is self._conn:
                        if mask & selectors.EVENT_READ:
                            self._read()
                        if mask & selectors.EVENT_WRITE and self._conn is not None:
                            self._flush()
                now = self.clock()
                if self._broken and self._conn is not None:
                    self._disconnect(self._broken, now)
                self._check_timeouts(now)
                self._periodic_send(now)
        except Exception as e:  # noqa: BLE001 - a bug must be visible in health(), not kill silently
            self._event(f"I/O thread stopped: {type(e).__name__}: {e}", error=True)
            raise
        finally:
            self._shutdown()

    def _timeout(self, now: float) -> float:
        t = self.timing.poll_interval_s
        if self._conn is not None:
            if self.tx_period is not None and self._tx is not None:
                t = min(t, self._next_send - now)
            t = min(t, self._last_bytes_at + self.timing.peer_idle_timeout_s - now)
        elif self.role == "client":
            t = min(t, (self._connect_deadline if self._connecting else self._next_attempt) - now)
        return max(t, 0.0)

    def _update_write_interest(self) -> None:
        if self._conn is None:
            return
        want = bool(self._out)
        if want != self._write_interest:
            ev = selectors.EVENT_READ | (selectors.EVENT_WRITE if want else 0)
            self._sel.modify(self._conn, ev, "conn")
            self._write_interest = want

    def _shutdown(self) -> None:
        for s in (self._conn, self._connecting, self._listener):
            if s is not None:
                try:
                    self._sel.unregister(s)
                except (KeyError, ValueError):
                    pass
                s.close()
        with self._cond:
            self._conn = self._connecting = self._listener = None
            self._cond.notify_all()
        self._sel.close()
        self._wake_r.close()
        self._wake_w.close()

    # --- connection management
    def _accept(self) -> None:
        try:
            sock, addr = self._listener.accept()
        except (BlockingIOError, InterruptedError):
            return
        except OSError as e:
            self._event(f"accept failed: {_errtext(e)}", error=True)
            return
        if self._peer_addrs is not None and _norm(addr[0]) not in self._peer_addrs:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            sock.close()
            with self._lock:
                self.c["refused_peers"] += 1
            self._event(f"refused {addr[0]}:{addr[1]}: not the configured vehicle {self.peer}", error=True)
            return
        if self._conn is not None:
            # one client at a time (QuaRC's stream server): reset the newcomer so it sees a refusal
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            sock.close()
            with self._lock:
                self.c["refused_clients"] += 1
            self._event(f"refused a second client {addr[0]}:{addr[1]}: one client at a time, "
                        f"{self._peer} is connected", error=True)
            return
        self._connected(sock, f"{addr[0]}:{addr[1]}")

    def _start_connect(self, now: float) -> None:
        try:
            infos = socket.getaddrinfo(self.uri.host, self.uri.port, socket.AF_UNSPEC, socket.SOCK_STREAM)
            fam, typ, proto, _, addr = infos[0]
            s = socket.socket(fam, typ, proto)
        except OSError as e:
            self._connect_failed(f"cannot resolve {self.uri.host}: {_errtext(e)}", now)
            return
        s.setblocking(False)
        err = s.connect_ex(addr)
        if err not in (0, errno.EINPROGRESS, errno.EWOULDBLOCK, errno.EALREADY):
            s.close()
            self._connect_failed(f"cannot connect to {self.uri}: {_errtext(err)}", now)
            return
        self._connecting = s
        self._connect_deadline = now + self.timing.connect_timeout_s
        self._sel.register(s, selectors.EVENT_WRITE, "connecting")

    def _finish_connect(self) -> None:
        s = self._connecting
        self._sel.unregister(s)
        self._connecting = None
        err = s.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
        if err:
            s.close()
            self._connect_failed(f"cannot connect to {self.uri}: {_errtext(err)}", self.clock())
            return
        self._connected(s, f"{self.uri.host}:{self.uri.port}")

    def _connect_failed(self, reason: str, now: float) -> None:
        with self._lock:
            self.c["connect_failures"] += 1
        self._schedule_retry(now)
        self._event(f"{reason}; retrying in {self._next_attempt - now:.3g} s", error=True)

    def _schedule_retry(self, now: float) -> None:
        self._next_attempt = now + self._backoff
        self._backoff = min(self._backoff * self.timing.backoff_factor, self.timing.backoff_max_s)

    def _connected(self, sock: socket.socket, peer: str) -> None:
        sock.setblocking(False)
        if sock.family in (socket.AF_INET, socket.AF_INET6):
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 0 if self.uri.nagle else 1)
        now = self.clock()
        with self._cond:
            self._conn, self._peer = sock, peer
            self._broken = None
            self._buf.clear()
            self._out.clear()
            self._window.clear()
            self._bad_fields.clear()
            self._quiet.clear()
            self._good_run = 0
            self._mismatch = None
            self._conn_accepted = 0
            self._last_bytes_at = now
            self._next_send = now
            self.c["connects"] += 1
            if self.c["connects"] > 1:
                self.c["reconnects"] += 1
        self._write_interest = False
        self._sel.register(sock, selectors.EVENT_READ, "conn")
        self._event(("accepted client " if self.role == "server" else "connected to ") + peer)

    def _disconnect(self, reason: str, now: float) -> None:
        sock = self._conn
        if sock is None:
            return
        try:
            self._sel.unregister(sock)
        except (KeyError, ValueError):
            pass
        sock.close()
        with self._cond:
            if self._buf:
                self.c["rx_partial_dropped"] += 1
                self.c["rx_bytes_dropped"] += len(self._buf)
                reason += f"; {len(self._buf)} bytes of an incomplete {self.rx.size}-byte message discarded"
            if self._out:
                self.c["tx_dropped"] += math.ceil(len(self._out) / self.tx.size)
            self._buf.clear()
            self._out.clear()
            self._conn, self._peer, self._broken = None, "", None
            self._write_interest = False
            self.c["disconnects"] += 1
        if self.role == "client":
            self._schedule_retry(now)
            reason += f"; reconnecting in {self._next_attempt - now:.3g} s"
        self._event(reason, error=True)

    def _check_timeouts(self, now: float) -> None:
        if self._connecting is not None and now >= self._connect_deadline:
            s = self._connecting
            self._sel.unregister(s)
            s.close()
            self._connecting = None
            self._connect_failed(f"cannot connect to {self.uri}: no answer within "
                                 f"{self.timing.connect_timeout_s:g} s", now)
        if self._conn is not None and now - self._last_bytes_at > self.timing.peer_idle_timeout_s:
            with self._lock:
                self.c["idle_disconnects"] += 1
            self._disconnect(f"peer {self._peer} silent for {self.timing.peer_idle_timeout_s:g} s: dropped", now)

    # --- data
    def _periodic_send(self, now: float) -> None:
        tx = self._tx
        if self.tx_period is None or self._conn is None or tx is None or now < self._next_send:
            return
        data, at, safety = tx
        if not safety and self.tx_max_age_s is not None and now - at > self.tx_max_age_s:
            # the caller stopped renewing it: silence, never a stale command that keeps the watchdog fed
            with self._lock:
                self.c["tx_stale_withheld"] += 1
            self._next_send = now + self.tx_period
            return
        self._send_bytes(data)
        self._next_send += self.tx_period
        if self._next_send < now:        # fell behind (a stall): resume the rate, do not burst
            self._next_send = now + self.tx_period

    def _flush(self) -> None:
        with self._lock:
            if not self._out or self._conn is None:
                return
            try:
                n = self._conn.send(self._out)
            except BlockingIOError:
                return
            except OSError as e:
                self._broken = f"send failed: {_errtext(e)}"
                return
            del self._out[:n]
            self.c["tx_bytes"] += n

    def _read(self) -> None:
        try:
            data = self._conn.recv(RECV_BYTES)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as e:
            self._disconnect(f"connection to {self._peer} lost: {_errtext(e)}", self.clock())
            return
        now = self.clock()
        if not data:
            self._disconnect(f"peer {self._peer} closed the connection", now)
            return
        self._last_bytes_at = now
        with self._lock:
            self.c["rx_bytes"] += len(data)
        self._buf += data
        size = self.rx.size
        n = len(self._buf) // size
        for i in range(n):
            self._message(self.rx.decode(bytes(self._buf[i * size:(i + 1) * size])), now)
        del self._buf[:n * size]
        if self.timing.residue_check and len(data) < RECV_BYTES:
            # the socket is drained: a peer sending whole messages leaves nothing pending here
            pending = len(self._buf) != 0
            self._quiet.append(pending)
            if pending:
                self._good_run = 0
            self._judge_mismatch()

    def _message(self, values: np.ndarray, now: float) -> None:
        with self._cond:
            self.c["rx_messages"] += 1
            mask = self.rx.bad_mask(values)
            nbad = int(mask.sum())
            bad = int(np.argmax(mask)) if nbad else -1
            self._good_run = 0 if nbad else self._good_run + 1
            if self._mismatch is not None:
                need = self.timing.mismatch_clear_messages if self._mismatch_on_values else self.timing.mismatch_window
                if self._good_run >= need:
                    self._clear_mismatch()
                else:
                    self.c["rx_rejected"] += 1
                    self.reject_fields["layout_mismatch"] += 1
                    return
            self._window.append(bad >= 0)
            self._bad_fields.append(nbad)
            if bad >= 0:
                self.c["rx_rejected"] += 1
                self.reject_fields[self.rx.names[bad]] += 1
                self.last_reject = self.rx.describe_bad(values, bad)
            else:
                self.c["rx_accepted"] += 1
                self._latest, self._latest_at = values, now
                self._seq += 1
                self._rx = (self._seq, values, now)
                self._conn_accepted += 1
                if self._conn_accepted == 1:
                    self._backoff = self.timing.backoff_initial_s   # this connection works
            self._judge_mismatch()
            self._cond.notify_all()

    def _clear_mismatch(self) -> None:
        reason, self._mismatch = self._mismatch, None
        self._window.clear()
        self._bad_fields.clear()
        self._quiet.clear()
        self.c["mismatch_cleared"] += 1
        self.events.append((self.clock(), f"layout mismatch cleared: {self._good_run} plausible, aligned "
                                          f"messages in a row (it was: {reason[:80]})"))

    def _judge_mismatch(self) -> None:
        if self._mismatch is not None:
            return
        t, reason, on_values = self.timing, None, False
        w, q = self._window, self._quiet
        full = max(t.mismatch_min_messages, t.mismatch_window)
        nrej = sum(w)
        spread = sum(self._bad_fields) / nrej if nrej else 0.0
        if len(w) >= full and nrej >= t.mismatch_fraction * len(w) and spread >= t.mismatch_min_bad_fields:
            on_values = True
            reason = (f"layout mismatch: {sum(w)} of the last {len(w)} messages are implausible "
                      f"(last: {self.last_reject}); the peer's messages are probably not "
                      f"{self.rx.n} float64 = {self.rx.size} bytes in this order and byte order")
        elif len(q) >= full and sum(q) >= t.mismatch_fraction * len(q):
            reason = (f"layout mismatch: the stream keeps pausing with part of a message pending "
                      f"({len(self._buf)} of {self.rx.size} bytes now); the peer's message size is not "
                      f"{self.rx.size} bytes ({self.rx.n} float64)")
        if reason:
            with self._lock:
                self._mismatch = reason
                self._mismatch_on_values = on_values
                self.c["layout_mismatches"] += 1
            self._event(reason, error=True)
