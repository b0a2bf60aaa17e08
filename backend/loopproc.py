"""The vehicle loops in a process of their own: `qball serve`'s API process never shares a GIL with a tick.

The **loop process** (`python -m backend.loopproc`, started and watched by `LoopProcess`) holds what flies:
every vehicle's session (backend/session.py: vehicle state, the 200 Hz loop, the flight monitor, the
recorder's queue and writer), the QuaRC links and the NatNet client.  It is built by the same code as the
in-process station (`backend.commands.station.build_state_from_args` with the same command line), so both fly the
same.

The **API process** (uvicorn, the console, the 3D view, the analyses' pool) talks to it only through:

- a **typed command queue** (the dataclasses below: `Arm`, `Disarm`, `SetInput`, `SetGains`, `SetReference`,
  `GainErrors`) over a local socket, each answered with its result and the vehicle's status;
- **shared-memory telemetry**: each vehicle's log rows in a ring (`RowRing`), written by its loop thread
  after every tick and read by anyone in the API process without a message, a lock or the loop;
- a status message per vehicle, `STATUS_RATE_HZ` times a second (recording, timing, link health, the
  monitor's words, the IDVD follower's progress).

`RemoteSession` is the API process's stand-in for a `VehicleSession`: the same surface the routes, the view,
the fleet monitor and the station log use, so none of them knows where the loop runs.

Safety:

- Land and Abort run on a lane of their own in the loop process (never behind an Arm being built); the API
  process sends them even while the loop process is being restarted (then there is nothing to land: a
  simulator starts again on the ground, a real vehicle's own link watchdog lands it).
- A loop process that dies is restarted (after `RESTART_DELAY_S`, doubling up to `RESTART_DELAY_MAX_S`); its
  vehicles start on the ground, the flight in progress ends; `/health` and the console's log say so.
- An API process that dies (its socket closes) leaves the loop process landing every airborne vehicle; it
  exits once they are all on the ground, or after `ORPHAN_LAND_S`.

Telemetry ordering: a row is written into its slot before the ring's count is raised (two stores of the same
thread; x86's stores are not reordered), and a reader copies a slot at most `capacity - window` rows behind
the writer, so a row read is never torn.
"""
from __future__ import annotations

import concurrent.futures as cf
import itertools
import math
import os
import pickle
import signal
import socket
import subprocess
import sys
import threading
import time
import types
from dataclasses import dataclass
from multiprocessing import shared_memory
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from backend.errors import LoopUnavailable
from backend.session import HISTORY_DECIMATION, LoopTiming, StorageError, telemetry_fields, telemetry_snapshot

STATUS_RATE_HZ = 20.0          # status messages per second (recording, timing, health, monitor, follower)
TIMING_EVERY = 4               # a vehicle's timing statistics in every 4th status (5 Hz, in turn): percentiles
HELLO_TIMEOUT_S = 120.0        # building the vehicles (imports, links) before the loop process says hello
COMMAND_TIMEOUT_S = 5.0        # a command's answer (an Arm builds a simulator, then waits a tick)
SAFETY_TIMEOUT_S = 2.0         # Land and Abort: taken at the next tick
RESTART_DELAY_S = 0.5          # a dead loop process is started again after this, doubling ...
RESTART_DELAY_MAX_S = 10.0     # ... up to this
ORPHAN_LAND_S = 15.0           # an orphaned loop process lands its vehicles for at most this long, then exits
HISTORY_S = 30.0               # the ring holds this much flight time (history()) ...
RING_MARGIN_ROWS = 512         # ... and this many rows more: a reader's copy is never overwritten
SAFETY_INPUTS = ("land", "abort")


# ---------------------------------------------------------------- the typed command queue
@dataclass(frozen=True)
class FeederSpec:
    """An IDVD follower to build in the loop process: its plan and re-plan settings, and the group of vehicles
    whose plans start together (`sim.planning.feed.StartTogether`; None: alone)."""
    plan: Any
    settings: Any
    group: int | None = None
    group_size: int = 1


@dataclass(frozen=True)
class Arm:
    vehicle: str
    mission_name: str
    waypoints: list
    feeder: FeederSpec | None
    start_position: tuple
    start_yaw_rad: float
    gains: Any
    sim: Any
    land_at_end: bool


@dataclass(frozen=True)
class Disarm:
    vehicle: str


@dataclass(frozen=True)
class SetInput:
    vehicle: str
    name: str
    value: float


@dataclass(frozen=True)
class SetGains:
    vehicle: str
    gains: Any


@dataclass(frozen=True)
class SetReference:
    vehicle: str
    pos: tuple
    vel: tuple
    acc: tuple
    yaw: float


@dataclass(frozen=True)
class GainErrors:
    """The vehicle's own checks of gains (a link layout's carried gains: `LinkVehicle.gain_errors`)."""
    vehicle: str
    gains: Any


COMMANDS = (Arm, Disarm, SetInput, SetGains, SetReference, GainErrors)


class LoopCommandError(RuntimeError):
    """An error the loop process raised that cannot be carried as itself."""


# ---------------------------------------------------------------- shared-memory telemetry
class RowRing:
    """A vehicle's log rows in shared memory: `capacity` rows of `ncols`, the count written so far and the count
    at the flight's start (its history begins there).  One writer (the loop thread), any number of readers, who
    never read the `margin` rows the writer reaches next."""

    HEADER = 4      # int64: rows written, rows written when the flight was armed, (spare)

    def __init__(self, ncols: int, capacity: int, name: str | None = None, create: bool = False,
                 margin: int = RING_MARGIN_ROWS):
        if not 0 < margin < capacity:
            raise ValueError(f"a ring of {capacity} rows cannot keep a margin of {margin}")
        self.ncols, self.capacity, self.margin = ncols, capacity, margin
        size = 8 * (self.HEADER + capacity * ncols)
        if create:
            self.shm = shared_memory.SharedMemory(create=True, size=size)
        else:
            self.shm = shared_memory.SharedMemory(name=name)
            _untrack(self.shm)
        self.header = np.ndarray((self.HEADER,), np.int64, self.shm.buf, 0)
        self.rows = np.ndarray((capacity, ncols), np.float64, self.shm.buf, 8 * self.HEADER)
        if create:
            self.header[:] = 0

    @property
    def name(self) -> str:
        return self.shm.name

    # writer (the loop thread)
    def __call__(self, row: np.ndarray) -> None:
        n = int(self.header[0])
        self.rows[n % self.capacity] = row
        self.header[0] = n + 1

    def mark_flight(self) -> None:
        self.header[1] = self.header[0]

    # readers
    def latest(self) -> tuple[int, np.ndarray | None]:
        n = int(self.header[0])
        return n, (self.rows[(n - 1) % self.capacity].copy() if n else None)

    def history(self, max_rows: int, step: int) -> np.ndarray:
        """The flight's rows, every `step`-th back from the latest, at most `max_rows`, oldest first."""
        n, start = int(self.header[0]), int(self.header[1])
        first = max(start, n - self.capacity + self.margin, n - max_rows * step)
        idx = np.arange(n - 1, first - 1, -step)[::-1]
        return self.rows[idx % self.capacity].copy() if len(idx) else np.zeros((0, self.ncols))

    def close(self, unlink: bool = False) -> None:
        del self.header, self.rows
        self.shm.close()
        if unlink:
            try:
                self.shm.unlink()
            except FileNotFoundError:
                pass


def _untrack(shm) -> None:
    """Python 3.11's resource tracker unlinks every segment a process attached to when that process exits: the
    loop process only attaches (the API process owns the segments), so its tracker must forget them."""
    try:
        from multiprocessing import resource_tracker
        resource_tracker.unregister(shm._name, "shared_memory")   # noqa: SLF001 - the name the tracker knows
    except Exception:  # noqa: BLE001 - a platform without the tracker: nothing to undo
        pass


def ring_capacity(dt: float) -> int:
    return int(math.ceil(HISTORY_S / dt)) + RING_MARGIN_ROWS


# ---------------------------------------------------------------- the API process's side
class _Flag:
    """`running` as the routes read it (`.is_set()`), from the loop process's status."""

    def __init__(self, remote: "RemoteSession"):
        self._remote = remote

    def is_set(self) -> bool:
        return self._remote.host.alive and bool(self._remote.status.get("running"))

    def wait(self, timeout: float | None = None) -> bool:
        end = time.monotonic() + (HELLO_TIMEOUT_S if timeout is None else timeout)
        while not self.is_set() and time.monotonic() < end:
            time.sleep(0.02)
        return self.is_set()


class _Timing:
    """`timing` as the routes and benches read it: the loop process's latest statistics."""

    def __init__(self, remote: "RemoteSession"):
        self._remote = remote

    def stats(self) -> dict:
        st = self._remote.status.get("timing")
        return dict(st) if st else LoopTiming(self._remote.period).stats()     # none yet: every figure 0

    @property
    def ticks(self) -> int:
        return int(self.stats().get("ticks", 0))

    @property
    def deadline_misses(self) -> int:
        return int(self.stats().get("deadline_misses", 0))


class FeederView:
    """The IDVD follower as the API process sees it: the plan in force (a re-plan replaces it), its time and
    its re-plans, from the loop process's status."""

    def __init__(self, plan, status: dict):
        self.plan = status["plan"] if "plan" in status else plan
        self.tau = status.get("tau")
        self.replans = list(status.get("replans") or [])


class RemoteVehicle:
    """`session.vehicle` in the API process: what the routes ask of a vehicle (its gain capabilities, link
    layout, address, health, state), forwarded to or mirrored from the loop process."""

    def __init__(self, remote: "RemoteSession", sim, simulated: bool):
        self._remote = remote
        self.sim = sim
        self.simulated = simulated
        self.gain_paths = None
        self.link = None
        self.uri = None
        self.mocap = None

    def describe(self, hello: dict) -> None:
        self.gain_paths = hello.get("gain_paths")
        self.link, self.uri = hello.get("link"), hello.get("uri")
        m = hello.get("mocap")
        self.mocap = None if m is None else types.SimpleNamespace(**m)

    @property
    def state(self) -> int:
        row = self._remote.latest_row()
        return int(row[self._remote.col["fsm_state"]]) if row is not None else int(self._remote.status.get("state", 0))

    def health(self) -> dict | None:
        return self._remote.status.get("health")

    @property
    def gains_version(self) -> int:
        return int(self._remote.status.get("gains_version", 0))

    @property
    def gains_confirmed(self) -> int:
        return int(self._remote.status.get("gains_confirmed", 0))

    def gain_errors(self, gains) -> list[dict]:
        return self._remote.host.command(GainErrors(self._remote.name, gains))

    def wait_for(self, predicate, timeout_s: float) -> bool:
        end = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() >= end:
                return False
            time.sleep(1.0 / STATUS_RATE_HZ / 2)
        return True

    def set_input(self, name: str, value: float) -> None:
        self._remote.set_input(name, value)

    def close(self) -> None:
        pass


class RemoteSession:
    """A vehicle whose loop runs in the loop process: the `VehicleSession` surface the API process uses."""

    loop_here = False

    def __init__(self, host: "LoopProcess", name: str, sim, gains, kind: str, simulated: bool, recordings_dir,
                 dt: float, speed: float = 1.0):
        from sim.flight import log_layout
        self.host, self.name, self.kind = host, name, kind
        self.sim = sim
        self.gains = gains
        self.gains_lock = threading.Lock()
        self.recordings_dir = recordings_dir
        self.dt, self.period = dt, dt / speed
        self.log_layout = log_layout(sim.vehicle.n_rotors)
        self.columns = self.log_layout.names()
        self.col = {n: i for i, n in enumerate(self.columns)}
        self.source = "sim" if simulated else "link"
        self.telemetry_fields = telemetry_fields(self.log_layout, simulated)
        self.vehicle = RemoteVehicle(self, sim, simulated)
        self.running = _Flag(self)
        self.timing = _Timing(self)
        self.tag_recordings = False
        self.min_free_bytes = 0
        self.realtime_priority = self.full_gc_every_s = None     # the loop process's (its settings)
        self.arm_refused: str | None = None
        self.mission_name: str | None = None
        self.waypoints: list = []
        self.land_at_end = False
        self.status: dict = {}
        self.ring: RowRing | None = None
        self._feeder_plan = None
        self._snapshot: tuple | None = None
        host.add(self)

    # -- mirrored state
    @property
    def error(self) -> str | None:
        return self.status.get("error") or self.host.failure()

    @property
    def priority(self) -> str:
        return self.status.get("priority", "normal")

    @property
    def storage_error(self) -> str | None:
        return self.status.get("storage_error")

    @property
    def storage_status(self) -> int:
        return int(self.status.get("storage_status", 503))

    @property
    def recording_name(self) -> str | None:
        return self.status.get("recording")

    @property
    def collector(self) -> dict | None:
        """The loop process's full garbage collections (backend/deadlines.py)."""
        return self.status.get("collector")

    @property
    def feeder(self) -> FeederView | None:
        if self._feeder_plan is None:
            return None
        return FeederView(self._feeder_plan, self.status.get("feeder") or {})

    def probe_storage(self) -> str | None:
        return self.storage_error

    def recordings_being_written(self) -> set[str]:
        return set(self.status.get("being_written") or ())

    def forget_flight(self) -> None:
        """The loop process started again: its vehicles are on the ground, nothing is armed."""
        self.mission_name, self.waypoints, self._feeder_plan, self.land_at_end = None, [], None, False
        self.status = {}
        self._snapshot = None

    # -- lifecycle (the station's one loop process)
    def start(self) -> None:
        self.host.start()

    def stop(self) -> None:
        self.host.stop()

    # -- readers
    def latest_row(self) -> np.ndarray | None:
        ring = self.ring
        return None if ring is None else ring.latest()[1]

    def snapshot(self) -> dict | None:
        ring = self.ring
        if ring is None:
            return None
        n, row = ring.latest()
        if row is None:
            return None
        st = self.status
        cached = self._snapshot
        if cached is not None and cached[0] == n and cached[1] is st:
            return cached[2]
        snap = telemetry_snapshot(row, self.col, self.telemetry_fields, source=self.source, kind=self.kind,
                                  name=self.name, mission=self.mission_name, recording=st.get("recording"),
                                  link=st.get("health"), extras=st.get("monitors") or {})
        self._snapshot = (n, st, snap)
        return snap

    def history(self) -> np.ndarray:
        ring = self.ring
        if ring is None:
            return np.zeros((0, len(self.columns)))
        return ring.history(int(HISTORY_S / (self.dt * HISTORY_DECIMATION)), HISTORY_DECIMATION)

    # -- commands
    def arm(self, mission_name: str, waypoints, feeder=None, start_position=(0.0, 0.0, 0.0),
            start_yaw_rad: float = 0.0, gains=None, sim=None, land_at_end: bool = False) -> str:
        gains = gains or self.gains
        spec = None if feeder is None else FeederSpec(
            feeder.plan, feeder.settings, None if feeder.together is None else id(feeder.together),
            1 if feeder.together is None else feeder.together.n)
        name = self.host.command(Arm(self.name, mission_name, list(waypoints), spec, tuple(start_position),
                                     float(start_yaw_rad), gains, sim, bool(land_at_end)))
        self.gains, self.mission_name, self.waypoints = gains, mission_name, list(waypoints)
        self.land_at_end = land_at_end
        self._feeder_plan = None if feeder is None else feeder.plan
        return name

    def disarm(self) -> str | None:
        name = self.host.command(Disarm(self.name))
        self.mission_name, self.waypoints, self._feeder_plan, self.land_at_end = None, [], None, False
        return name

    def set_input(self, name: str, value: float) -> None:
        self.host.command(SetInput(self.name, name, float(value)))

    def set_gains(self, gains) -> None:
        self.host.command(SetGains(self.name, gains))
        self.gains = gains

    def patch_gains(self, build):
        with self.gains_lock:
            new = build(self.gains)
            self.set_gains(new)
            return new

    def set_reference(self, pos, vel, acc, yaw) -> None:
        self.host.command(SetReference(self.name, tuple(map(float, pos)), tuple(map(float, vel)),
                                       tuple(map(float, acc)), float(yaw)))


class LoopProcess:
    """Starts the loop process for the station's vehicles, sends it commands, keeps their status, and starts it
    again when it dies.  `args` is `qball serve`'s command line (the loop process builds from it what the
    in-process station would)."""

    def __init__(self, args, on_event=None):
        self.args = args
        self.on_event = on_event or (lambda text, level: None)
        self.sessions: dict[str, RemoteSession] = {}
        self.alive = False
        self.pid: int | None = None
        self.restarts = 0
        self.deaths: list[dict] = []          # each unexpected end: time, exit code, in words
        self.start_error: str | None = None
        self._conn: Connection | None = None
        self._proc: subprocess.Popen | None = None
        self._send_lock = threading.Lock()
        self._pending: dict[int, cf.Future] = {}
        self._ids = itertools.count(1)
        self._hello = threading.Event()
        self._stopping = threading.Event()
        self._go = threading.Event()
        # the supervisor exists from the start, at this process's priority: it starts the loop process, which
        # inherits the niceness of the thread that starts it (the API process may lower its own: `api_nice`)
        self._thread = threading.Thread(target=self._supervise, name="loop-process", daemon=True)
        self._thread.start()

    def add(self, s: RemoteSession) -> None:
        self.sessions[s.name] = s

    # -- lifecycle
    def start(self, wait: bool = True) -> None:
        """Start the supervisor (idempotent); wait: until the vehicles are built (LoopUnavailable on failure)."""
        if not self._go.is_set():
            for s in self.sessions.values():
                if s.ring is None:
                    s.ring = RowRing(len(s.columns), ring_capacity(s.dt), create=True)
            self._go.set()
        if wait:
            self._hello.wait(HELLO_TIMEOUT_S)
            if self.start_error:
                raise LoopUnavailable(self.start_error)

    def stop(self) -> None:
        if self._stopping.is_set():
            return
        self._stopping.set()
        proc = self._proc
        if proc is not None and proc.poll() is None:
            try:
                self._send(("stop",))
            except (OSError, LoopUnavailable):
                pass
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
        self._go.set()
        self._thread.join(5)
        for s in self.sessions.values():
            if s.ring is not None:
                s.ring.close(unlink=True)
                s.ring = None

    def failure(self) -> str | None:
        """Why the loop process is not running when it should (None: it runs, or is starting for the first time)."""
        return None if self.alive or not (self.start_error or self.deaths) else self.down_reason()

    def down_reason(self) -> str:
        if self.start_error:
            return f"the control loop's process could not start: {self.start_error}"
        if self.deaths:
            return f"the control loop's process stopped ({self.deaths[-1]['why']}): starting it again"
        return "the control loop's process is starting"

    def report(self) -> dict:
        """For /health: the loop process, its restarts and the last unexpected end."""
        return {"pid": self.pid, "running": self.alive, "restarts": self.restarts,
                "last_death": self.deaths[-1] if self.deaths else None}

    # -- commands
    def command(self, cmd):
        """Send one command, wait for its answer (the vehicle's status comes with it); its result or its error."""
        safety = isinstance(cmd, SetInput) and cmd.name in SAFETY_INPUTS
        if not self.alive:
            if safety:
                # Land and Abort are never refused: with no loop process nothing flies from this station
                # (a simulator starts again on the ground; a real vehicle's link watchdog lands it)
                self.on_event(f"{cmd.vehicle}: {cmd.name} while the control loop's process is down: "
                              f"{self.down_reason()}", "warn")
                return None
            raise LoopUnavailable(self.down_reason())
        fut: cf.Future = cf.Future()
        key = next(self._ids)
        self._pending[key] = fut
        try:
            self._send(("cmd", key, cmd))
            return fut.result(timeout=SAFETY_TIMEOUT_S if safety else COMMAND_TIMEOUT_S)
        except cf.TimeoutError:
            raise LoopUnavailable(f"the control loop's process did not answer {type(cmd).__name__} in "
                                  f"{SAFETY_TIMEOUT_S if safety else COMMAND_TIMEOUT_S:g} s") from None
        finally:
            self._pending.pop(key, None)

    def _send(self, msg) -> None:
        conn = self._conn
        if conn is None:
            raise LoopUnavailable(self.down_reason())
        data = pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL)
        with self._send_lock:
            conn.send_bytes(data)

    # -- the supervisor thread (it starts the process: PR_SET_PDEATHSIG follows this thread, which lives as long
    #    as the station)
    @property
    def supervisor_tid(self) -> int | None:
        """The supervisor thread's kernel id (the thread whose niceness the loop process inherits)."""
        return self._thread.native_id

    def _supervise(self) -> None:
        self._go.wait()
        delay = RESTART_DELAY_S
        while not self._stopping.is_set():
            started = time.monotonic()
            code = self._run_once()
            if self._stopping.is_set():
                break
            why = _exit_words(code)
            self.deaths.append({"time": time.strftime("%H:%M:%S"), "exit_code": code, "why": why})
            if self.start_error and not self.restarts and not self._hello.is_set():
                self._hello.set()
                break                         # never came up: the command line or a link is wrong
            for s in self.sessions.values():
                s.forget_flight()
            self.restarts += 1
            self.on_event(f"the control loop's process stopped ({why}); the flights in progress ended. "
                          f"Starting it again (restart {self.restarts})", "error")
            delay = RESTART_DELAY_S if time.monotonic() - started > 60 else min(2 * delay, RESTART_DELAY_MAX_S)
            self._stopping.wait(delay)

    def _run_once(self) -> int | None:
        parent, child = socket.socketpair()
        env = dict(os.environ)
        import sim
        if sim.NUMBA_CACHE is not None:
            env["QBALL_NUMBA_CACHE"] = str(sim.NUMBA_CACHE.parent)   # the very cache this station warmed
        try:
            self._proc = subprocess.Popen([sys.executable, "-m", "backend.loopproc", str(child.fileno())],
                                          pass_fds=(child.fileno(),), env=env)
        except OSError as e:
            self.start_error = f"cannot start {sys.executable}: {e}"
            return None
        finally:
            child.close()
        self.pid = self._proc.pid
        conn = Connection(parent.detach())
        self._conn = conn
        try:
            self._send(("spec", self.args, {n: s.ring.name for n, s in self.sessions.items()}))
            while True:
                try:
                    msg = pickle.loads(conn.recv_bytes())
                except (EOFError, OSError):
                    break
                self._handle(msg)
        finally:
            self.alive = False
            self._conn = None
            conn.close()
            for fut in list(self._pending.values()):
                if not fut.done():
                    fut.set_exception(LoopUnavailable("the control loop's process stopped before answering"))
        try:
            return self._proc.wait(10)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            return self._proc.wait(5)

    def _handle(self, msg) -> None:
        kind = msg[0]
        if kind == "status":
            for name, st in msg[1].items():
                s = self.sessions.get(name)
                if s is not None:
                    s.status = _merged(s.status, st)
        elif kind == "reply":
            _, key, ok, value, name, st = msg
            s = self.sessions.get(name)
            if s is not None and st is not None:
                s.status = _merged(s.status, st)
            fut = self._pending.get(key)
            if fut is not None and not fut.done():
                fut.set_result(value) if ok else fut.set_exception(_error(value))
        elif kind == "hello":
            for name, h in msg[1].items():
                self.sessions[name].vehicle.describe(h)
                self.sessions[name].status = h["status"]
            self.alive, self.start_error = True, None
            self._hello.set()
        elif kind == "event":
            self.on_event(msg[1], msg[2])
        elif kind == "error":
            self.start_error = msg[1]


def _merged(old: dict, new: dict) -> dict:
    """A status message on the last: the loop's timing and the plan come only now and then (a new dict each time:
    readers cache by it)."""
    out = dict(new)
    for k in ("timing", "collector"):
        if k not in out and k in old:
            out[k] = old[k]
    f, g = out.get("feeder"), old.get("feeder") or {}
    if f is not None and "plan" not in f and g.get("plan_key") == f.get("plan_key") and "plan" in g:
        out["feeder"] = {**f, "plan": g["plan"]}
    return out


def _exit_words(code: int | None) -> str:
    if code is None:
        return "it could not be started"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


def _error(value) -> Exception:
    kind, a, b = value
    if kind == "StorageError":
        return StorageError(a, b)
    if kind == "pickled":
        try:
            return pickle.loads(a)
        except Exception:  # noqa: BLE001 - an error that does not unpickle is still said in words
            pass
    return LoopCommandError(b)


def _error_value(e: BaseException):
    if isinstance(e, StorageError):
        return ("StorageError", e.status, e.message)
    try:
        data = pickle.dumps(e)
        pickle.loads(data)
        return ("pickled", data, str(e))
    except Exception:  # noqa: BLE001
        return ("words", None, f"{type(e).__name__}: {e}")


# ---------------------------------------------------------------- the loop process
def remote_sessions(args, settings, n: int, sim, gains, kind: str) -> list:
    """The first n vehicles as the API process sees them when their loops run in the loop process."""
    from backend.state import slot_configs

    host = LoopProcess(args)
    rec_dir = Path(settings.data_dir) / "recordings"
    out = []
    for slot in settings.vehicles[:n]:
        v_sim, v_gains = slot_configs(slot, sim, gains)
        out.append((RemoteSession(host, slot.name, v_sim, v_gains, kind, kind == "sim", rec_dir, v_sim.settings.dt_s,
                                  speed=args.speed if kind == "sim" else 1.0), v_sim))
    return out


class LoopHost:
    """What runs in the loop process: the station's vehicle sessions, built from `qball serve`'s command line."""

    def __init__(self, conn: Connection):
        self.conn = conn
        self._send_lock = threading.Lock()
        self._orphaned = threading.Event()
        self._stop = threading.Event()
        self._together: dict[int, Any] = {}
        # Land and Abort on threads of their own: never behind an Arm building its simulator
        self._safety = cf.ThreadPoolExecutor(max_workers=4, thread_name_prefix="loop-safety")
        self._commands = cf.ThreadPoolExecutor(max_workers=4, thread_name_prefix="loop-command")
        self.state = None
        self.rings: dict[str, RowRing] = {}

    def send(self, msg) -> None:
        data = pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL)
        with self._send_lock:
            self.conn.send_bytes(data)

    def run(self) -> int:
        msg = pickle.loads(self.conn.recv_bytes())
        assert msg[0] == "spec", msg[0]
        _, args, ring_names = msg
        try:
            self.build(args, ring_names)
        except BaseException as e:  # noqa: BLE001 - said to the API process, which stops with it
            self.send(("error", str(e) or type(e).__name__))
            return 2
        for s in self.state.sessions.values():
            s.start()
        end = time.monotonic() + HELLO_TIMEOUT_S / 2
        for s in self.state.sessions.values():      # the first tick loads the compiled code; then the loop's
            s.running.wait(max(0.0, end - time.monotonic()))     # first timed tick, on its phase of the period
            while s.running.is_set() and s.timing.ticks == 0 and time.monotonic() < end:
                time.sleep(s.period / 4)
        self.send(("hello", {n: {**_describe(s), "status": {**self._status(s), "timing": s.timing.stats()}}
                             for n, s in self.state.sessions.items()}))
        threading.Thread(target=self._publish, name="loop-status", daemon=True).start()
        self._read()
        if self._orphaned.is_set():
            self._land_all()
        self._stop.set()
        for s in self.state.sessions.values():
            s.stop()
        return 0

    def build(self, args, ring_names: dict) -> None:
        from backend import deadlines, workers
        from backend.commands.station import build_state_from_args
        self.state = build_state_from_args(args, loop_process=False)
        deadlines.apply_settings(self.state)
        workers.start()                  # the re-planner's forkserver, guarded to die with this process
        for name, s in self.state.sessions.items():
            ring = RowRing(len(s.columns), ring_capacity(s.dt), name=ring_names[name])
            self.rings[name] = s.sink = ring

    def _read(self) -> None:
        while True:
            try:
                msg = pickle.loads(self.conn.recv_bytes())
            except (EOFError, OSError):
                self._orphaned.set()     # the API process is gone
                return
            if msg[0] == "stop":
                return
            if msg[0] == "cmd":
                _, key, cmd = msg
                lane = self._safety if isinstance(cmd, SetInput) and cmd.name in SAFETY_INPUTS else self._commands
                lane.submit(self._execute, key, cmd)

    def _execute(self, key: int, cmd) -> None:
        s = self.state.sessions.get(cmd.vehicle)
        try:
            if s is None:
                raise KeyError(f"no vehicle {cmd.vehicle}")
            value = self._apply(s, cmd)
            ok = True
        except BaseException as e:  # noqa: BLE001 - the caller gets it
            value, ok = _error_value(e), False
        try:
            self.send(("reply", key, ok, value, cmd.vehicle, None if s is None else self._status(s)))
        except OSError:
            pass

    def _apply(self, s, cmd):
        if isinstance(cmd, SetInput):
            return s.set_input(cmd.name, cmd.value)
        if isinstance(cmd, Arm):
            name = s.arm(cmd.mission_name, cmd.waypoints, feeder=self._feeder(cmd.feeder),
                         start_position=cmd.start_position, start_yaw_rad=cmd.start_yaw_rad, gains=cmd.gains,
                         sim=cmd.sim, land_at_end=cmd.land_at_end)
            s.call(lambda: None)         # one tick of the new flight is in the ring before the answer
            return name
        if isinstance(cmd, Disarm):
            return s.disarm()
        if isinstance(cmd, SetGains):
            return s.set_gains(cmd.gains)
        if isinstance(cmd, SetReference):
            return s.set_reference(cmd.pos, cmd.vel, cmd.acc, cmd.yaw)
        if isinstance(cmd, GainErrors):
            return s.vehicle.gain_errors(cmd.gains)
        raise TypeError(f"not a loop command: {type(cmd).__name__}")

    def _feeder(self, spec: FeederSpec | None):
        if spec is None:
            return None
        from backend import workers
        from sim.planning.feed import ReferenceFeeder, StartTogether
        together = None
        if spec.group is not None:
            together = self._together.get(spec.group)
            if together is None:
                together = self._together[spec.group] = StartTogether(spec.group_size)
        return ReferenceFeeder(spec.plan, spec.settings, together, workers.replanner(self.state.settings))

    def _status(self, s) -> dict:
        """A vehicle's status (without the loop's timing and the plan: `_publish` adds them now and then)."""
        v = s.vehicle
        mon = {}
        for m in s.monitors:
            mon.update(getattr(m, "telemetry", dict)())
        st = {"running": s.running.is_set(), "error": s.error, "recording": s.recording_name,
              "being_written": sorted(s.recordings_being_written()), "storage_error": s.probe_storage(),
              "storage_status": s.storage_status, "priority": s.priority, "health": v.health(), "monitors": mon,
              "state": int(v.state), "gains_version": getattr(v, "gains_version", 0),
              "gains_confirmed": getattr(v, "gains_confirmed", 0)}
        f = s.feeder
        if f is not None:
            st["feeder"] = {"tau": f.tau, "replans": list(f.replans), "plan_key": id(f.plan)}
        return st

    def _publish(self) -> None:
        from backend import deadlines
        period = 1.0 / STATUS_RATE_HZ
        sent_plans: dict[str, int] = {}
        for k in itertools.count():
            if self._stop.wait(period):
                return
            out = {}
            for i, (n, s) in enumerate(self.state.sessions.items()):
                st = out[n] = self._status(s)
                if (k + i) % TIMING_EVERY == 0:        # the vehicles' statistics in turn: no burst of them
                    st["timing"], st["collector"] = s.timing.stats(), deadlines.stats()
                f = st.get("feeder")
                if f is not None and sent_plans.get(n) != f["plan_key"]:
                    f["plan"] = s.feeder.plan      # a new flight or a re-plan: the API process draws it
                    sent_plans[n] = f["plan_key"]
            try:
                self.send(("status", out))
            except OSError:
                return

    def _land_all(self) -> None:
        """The API process is gone: land every airborne vehicle, wait until all are down (at most ORPHAN_LAND_S)."""
        from backend.interlocks import ON_GROUND
        sessions = list(self.state.sessions.values())
        for s in sessions:
            try:
                s.set_input("land", 1)
            except Exception:  # noqa: BLE001 - land the others anyway
                pass
        end = time.monotonic() + ORPHAN_LAND_S
        while time.monotonic() < end and not all(int(s.vehicle.state) in ON_GROUND for s in sessions):
            time.sleep(0.1)
        time.sleep(0.05)


def _describe(s) -> dict:
    v = s.vehicle
    m = v.mocap
    return {"gain_paths": v.gain_paths, "link": getattr(v, "link", None) if v.gain_paths is not None else None,
            "uri": getattr(v, "uri", None),
            "mocap": None if m is None else {"server": tuple(m.server), "body": m.body}}


def main(argv: list[str]) -> int:
    conn = Connection(int(argv[0]))
    signal.signal(signal.SIGINT, signal.SIG_IGN)      # Ctrl-C in the terminal is the API process's to act on
    return LoopHost(conn).run()


if __name__ == "__main__":
    # run as backend.loopproc, not __main__: the commands unpickle as backend.loopproc's classes
    from backend.loopproc import main as _main
    sys.exit(_main(sys.argv[1:]))
