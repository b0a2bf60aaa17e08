"""A vehicle session: the 200 Hz loop on its own thread, commands applied between ticks, every flight recorded.

The loop owns the vehicle: anything of the `sim.vehicle_protocol.Vehicle` surface (the embedded
simulator `sim.flight.Flight`, a link to the real Qball, the emulated Qball's onboard model).
Everything else talks to it through `submit`, which
queues a function to run at the next tick boundary, so a command or a gain
change is never applied mid-tick.  Readers get `snapshot()` (the latest
telemetry) and `history()` (a decimated ring of recent rows); neither ever
blocks the loop.  Each flight (from arm to landed/aborted) is recorded to its own
gzip-compressed CSV (recording.md format): the loop only queues each row, a
writer thread formats and writes them in batches, with a sync flush every second
(a killed server loses at most that second; a stop writes everything).
"""
from __future__ import annotations

import collections
import concurrent.futures as cf
import datetime as _dt
import errno
import math
import os
import queue
import shutil
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from sim.control.gains import GainsConfig, gains_header
from sim.flight import Flight, log_layout
from sim.guidance.waypoints import Waypoint
from sim.guidance.waypoints import ST_ABORTED, ST_LANDED, STATE_NAMES, LAND_REASONS
from sim.layout import Layout
from sim.vehicle_protocol import Vehicle
from backend import deadlines
from backend.recorder import BackgroundRecorder

HISTORY_DECIMATION = 4          # one history row every 4 ticks: 50 Hz at a 200 Hz loop
RECORDING_FLUSH_S = 1.0         # the recording is synced to disk this often
RECORDING_SUFFIX = ".csv.gz"
# The telemetry frame: slots of the log row (sim.flight.LOG_ROW; a rotor block gives one field per rotor of the
# vehicle, pwm1..pwmN).  What a real vehicle has (motion capture, onboard estimates, sensors, commands, state):
# every view reads these.
TELEMETRY_SLOTS = ("t", "mocap_x", "mocap_y", "mocap_z", "mocap_roll", "mocap_pitch", "mocap_yaw", "sonar",
                   "est_roll", "est_pitch",
                   "cmd_x", "cmd_y", "cmd_z", "cmd_yaw", "cmd_roll", "cmd_pitch", "cmd_z_sigmoid",
                   "pwm", "battery_v", "fsm_state", "wp_index", "guidance",
                   "flag_mocap_lost", "flag_link_timeout", "flag_land", "land_reason", "throttle_stick")
# The simulator's truth: an overlay, in the telemetry only when the vehicle is simulated (source "sim").
TRUTH_FIELDS = ["true_x", "true_y", "true_z", "true_roll", "true_pitch", "true_yaw"]


def telemetry_fields(layout: Layout, simulated: bool, slots=TELEMETRY_SLOTS) -> list[str]:
    """The telemetry frame of a vehicle whose log row is `layout`: these slots element by element (a rotor block
    as pwm1..pwmN), and the truth overlay when simulated."""
    out = []
    for key in slots:
        slot = layout.slots[key]
        out += [key] if slot.size == 1 else [f"{key}{k + 1}" for k in range(slot.size)]
    return out + (TRUTH_FIELDS if simulated else [])


# the Qball-X4's frame (four rotors), for readers that know no vehicle
TELEMETRY_FIELDS = telemetry_fields(log_layout(4), False)


class StorageError(OSError):
    """The recordings folder cannot take a flight: `status` is 507 (no space) or 503 (not writable)."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status, self.message = status, message

    def __str__(self) -> str:
        return self.message


NO_SPACE = (errno.ENOSPC, getattr(errno, "EDQUOT", errno.ENOSPC))
STORAGE_PROBE_S = 1.0        # a storage error is re-checked at most this often (it clears when space returns)


class LoopTiming:
    """Tick compute time and lateness against the monotonic schedule, over a sliding window of the last `window`
    ticks (in arrays: the statistics, order-free, read them as they are)."""

    def __init__(self, dt: float, window: int = 2000):
        self.dt = dt
        self._compute = np.zeros(window)
        self._late = np.zeros(window)
        self._next = 0                # the window's slot the next tick goes into ...
        self._filled = 0              # ... and how many of its slots hold ticks
        self.ticks = 0
        self.deadline_misses = 0
        self.skipped = 0              # periods dropped when the loop resynchronised after a stall
        self.worst_compute_s = 0.0
        self.worst_late_s = 0.0

    def add(self, compute_s: float, late_s: float) -> None:
        i = self._next
        self._compute[i] = compute_s
        self._late[i] = late_s
        self._next = (i + 1) % self._compute.size
        self._filled = min(self._filled + 1, self._compute.size)
        self.ticks += 1
        self.worst_compute_s = max(self.worst_compute_s, compute_s)
        self.worst_late_s = max(self.worst_late_s, late_s)
        if compute_s > self.dt or late_s > self.dt:
            self.deadline_misses += 1

    def skip(self, periods: int) -> None:
        """The loop fell so far behind that it dropped `periods` ticks: each is a missed deadline."""
        self.skipped += periods
        self.deadline_misses += periods

    def clear_window(self) -> None:
        """Empty the sliding window (the counts and the worst-ever values stay)."""
        self._next = self._filled = 0

    def stats(self) -> dict:
        n = self._filled
        c = self._compute[:n] if n else np.zeros(1)
        lt = self._late[:n] if n else np.zeros(1)
        return {"ticks": self.ticks, "rate_hz": 1.0 / self.dt, "deadline_misses": self.deadline_misses,
                "skipped_ticks": self.skipped, "lateness_worst_ever_ms": float(self.worst_late_s * 1e3),
                "tick_mean_ms": float(c.mean() * 1e3), "tick_p99_ms": float(np.percentile(c, 99) * 1e3),
                "tick_worst_ms": float(c.max() * 1e3), "tick_worst_ever_ms": float(self.worst_compute_s * 1e3),
                "lateness_mean_ms": float(lt.mean() * 1e3), "lateness_p99_ms": float(np.percentile(lt, 99) * 1e3),
                "lateness_worst_ms": float(lt.max() * 1e3)}


def telemetry_snapshot(row: np.ndarray, col: dict, fields: list[str], *, source: str, kind: str, name: str | None,
                       mission: str | None, recording: str | None, link: dict | None, extras: dict) -> dict:
    """The telemetry dict of a log row (what the console, the WebSocket and /api/status show): `fields` of the row
    (NaN as None), the state machine's words, the mission and recording, the link's health (None: the embedded
    simulator) and the monitors' words (`extras`)."""
    snap = {k: (None if math.isnan(v := float(row[col[k]])) else v) for k in fields}
    snap["source"] = source
    st = int(row[col["fsm_state"]])
    snap["fsm_state_name"] = STATE_NAMES[st] if 0 <= st < len(STATE_NAMES) else str(st)
    lr = int(row[col["land_reason"]])
    snap["land_reason_name"] = LAND_REASONS[lr] if 0 <= lr < len(LAND_REASONS) else str(lr)
    snap["mission"] = mission
    snap["recording"] = recording
    snap["vehicle_kind"] = kind
    snap["vehicle"] = name
    snap["link"] = link if link is not None else {"connected": True, "kind": "embedded simulator"}
    snap.update(extras)
    return snap


class VehicleSession:
    """Runs `vehicle.tick()` every dt seconds on a thread; see the module docstring."""

    loop_here = True      # its loop runs in this process (backend/loopproc.py RemoteSession: in the loop process)

    def __init__(self, make_vehicle: Callable[[list[Waypoint], GainsConfig], Any], gains: GainsConfig,
                 recordings_dir: Path, dt: float = 0.005, record_tail_s: float = 2.0, kind: str = "sim",
                 realtime: bool = True, speed: float = 1.0, name: str | None = None,
                 home_position=(0.0, 0.0, 0.0)):
        self._make = make_vehicle
        self.name = name              # the station's name for it (?vehicle=NAME)
        self.tag_recordings = False   # a station of several vehicles puts the name in each recording's name
        self.gains = gains
        # one lock around read-merge-validate-apply of the gains, so two patches never lose each other
        self.gains_lock = threading.Lock()
        self.min_free_bytes = 0
        self.full_gc_every_s: float | None = None    # set: full collections paced by this loop (backend/deadlines.py)
        self.realtime_priority: int | None = None    # set: the loop thread asks for SCHED_FIFO at this priority
        self.priority = "normal"                     # what the loop thread runs at, in words (/health)
        self.storage_error: str | None = None
        self.storage_status = 503         # the HTTP status of storage_error: 507 no space, 503 otherwise
        self._storage_checked = 0.0
        self.recordings_dir = Path(recordings_dir)
        self.recordings_dir.mkdir(parents=True, exist_ok=True)
        self.dt = dt
        self.kind = kind
        self.realtime = realtime
        self.period = dt / speed      # wall seconds per tick: speed > 1 flies the simulator faster than real time
        self.record_tail_s = record_tail_s
        self.vehicle: Vehicle = make_vehicle([], gains, tuple(home_position), 0.0)
        # where the telemetry comes from: "sim" (a simulator, truth known) or "link" (a vehicle)
        self.source = "sim" if self.vehicle.simulated else "link"
        # the log row of this vehicle (one pwm and true_v per rotor of its vehicle file: sim.flight.LOG_ROW)
        self.log_layout = self.vehicle.log_layout
        self.columns = list(self.vehicle.columns)
        self.col = {n: i for i, n in enumerate(self.columns)}
        self.telemetry_fields = telemetry_fields(self.vehicle.log_layout, self.vehicle.simulated)
        self.mission_name: str | None = None
        self.arm_refused: str | None = None   # why the last arm was refused (take-off refused until one succeeds)
        self.feeder = None      # sim.planning.feed.ReferenceFeeder while an IDVD mission is armed
        self.waypoints: list[Waypoint] = []
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._row: np.ndarray | None = None            # the latest tick's row (the loop only stores it)
        self._snapshot: tuple[np.ndarray, dict] | None = None   # (row, its telemetry dict), built on demand
        self._history: collections.deque = collections.deque(maxlen=int(30.0 / (dt * HISTORY_DECIMATION)))
        self.timing = LoopTiming(self.period)
        self._writer: BackgroundRecorder | None = None
        self._closing: list[BackgroundRecorder] = []     # recordings finishing their last batch
        self._tail_ticks = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="vehicle-loop", daemon=True)
        self.running = threading.Event()
        self.error: str | None = None
        # called on the loop thread after every tick with (session, row): the interlocks' flight monitor
        self.monitors: list[Callable[[VehicleSession, np.ndarray], None]] = []
        self.land_at_end = False        # the armed mission lands once flown (backend/interlocks.py)
        # called on the loop thread with each tick's row, and `mark_flight()` when a flight is armed: the
        # loop process's shared-memory ring (backend/loopproc.py RowRing)
        self.sink = None

    # ------------------------------------------------------------ lifecycle
    def start(self) -> None:
        # A thread that wants the GIL waits up to the switch interval (5 ms by default: a whole tick)
        # while another thread computes in Python (a request parsing YAML, a diagnosis).  A tenth of a
        # period bounds how late the loop can start a tick because of the rest of the server.
        # (a tenth of the real tick: a loop flown faster than real time must not make every thread switch
        # every few microseconds)
        sys.setswitchinterval(min(sys.getswitchinterval(), self.dt / 10))
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        self._close_recording()
        for w in self._closing:
            w.close()             # everything queued reaches the disk before the server goes
        self.vehicle.close()

    # ------------------------------------------------------------ commands (any thread)
    def submit(self, fn: Callable[[], Any]) -> cf.Future:
        """Run fn on the loop thread before the next tick; the future gets its result or exception."""
        fut: cf.Future = cf.Future()
        if not self._thread.is_alive():
            # not started (tests) or stopped: apply directly, the loop is not running
            try:
                fut.set_result(fn())
            except Exception as e:  # noqa: BLE001 - handed to the caller through the future
                fut.set_exception(e)
            return fut
        self._queue.put((fn, fut))
        return fut

    def call(self, fn: Callable[[], Any], timeout: float = 2.0):
        return self.submit(fn).result(timeout=timeout)

    def arm(self, mission_name: str, waypoints: list[Waypoint], feeder=None,
            start_position=(0.0, 0.0, 0.0), start_yaw_rad: float = 0.0, gains: GainsConfig | None = None,
            sim=None, land_at_end: bool = False) -> str:
        """A fresh vehicle on the floor with this mission; a new recording starts. Returns its file name.

        The recording is opened first: if the folder cannot take it (StorageError) the vehicle is not
        touched.  A new simulator is built on the calling thread; the loop only swaps it in, so
        arming never stretches a tick.
        feeder: a ReferenceFeeder for an IDVD mission (take off and hover at the start, then follow).
        gains, sim: this flight's configs (a mission's overrides); the gains stay in force after it.
        land_at_end: land once the mission is flown (the state machine's, for waypoints; the flight
        monitor's, once an IDVD plan is flown).
        """
        gains = gains or self.gains
        writer = self._new_writer(mission_name, gains)
        try:
            fresh = None
            if not self.vehicle.persistent:
                fresh = self._make(waypoints, gains, start_position, start_yaw_rad, **({"sim": sim} if sim else {}))
        except BaseException:
            writer.close()
            writer.path.unlink(missing_ok=True)
            raise

        def do():
            self._close_recording()
            if fresh is not None:
                self.vehicle.close()
                self.vehicle = fresh
            else:
                self.vehicle.new_flight(waypoints)
                if gains is not self.gains:
                    self.vehicle.set_gains(gains)
            self.vehicle.set_land_at_end(land_at_end and feeder is None)
            self.land_at_end = land_at_end
            for mon in self.monitors:
                getattr(mon, "on_arm", lambda: None)()
            self.gains = gains
            self.mission_name = mission_name
            self.waypoints = list(waypoints)
            self.feeder = feeder
            self._history.clear()
            if self.sink is not None:
                self.sink.mark_flight()
            self._writer = writer
            self._tail_ticks = -1
            self.storage_error = None
            return writer.path.name
        return self.call(do)

    def disarm(self) -> str | None:
        """Back to idle on the ground: the throttle down, the recording closed now (no tail: nothing flew
        after it), no mission armed, so Take off needs a new Arm.  The caller checks the vehicle is on the
        ground.  Returns the recording that was closed (None: none was open)."""
        def do():
            name = self.recording_name
            for k in ("throttle", "land"):
                self.vehicle.set_input(k, 0)
            self._close_recording()
            self.vehicle.set_land_at_end(False)
            self.land_at_end = False
            self.mission_name = None
            self.waypoints = []
            self.feeder = None
            return name
        return self.call(do)

    def patch_gains(self, build: Callable[[GainsConfig], GainsConfig]) -> GainsConfig:
        """build(gains in force) -> new gains, applied at the next tick; serialised, so no update is lost."""
        with self.gains_lock:
            new = build(self.gains)
            self.set_gains(new)
            return new

    def set_input(self, name: str, value: float) -> None:
        self.call(lambda: self.vehicle.set_input(name, value))

    def set_gains(self, gains: GainsConfig) -> None:
        def do():
            self.vehicle.set_gains(gains)
            self.gains = gains
        self.call(do)

    def set_reference(self, pos, vel, acc, yaw) -> None:
        self.submit(lambda: self.vehicle.set_reference(pos, vel, acc, yaw))

    # ------------------------------------------------------------ readers (any thread)
    def snapshot(self) -> dict | None:
        """The latest telemetry as a dict; built by the reader (at its rate, not the loop's 200 Hz), once per row."""
        row, cached = self._row, self._snapshot
        if row is None:
            return None
        if cached is not None and cached[0] is row:
            return cached[1]
        snap = self._make_snapshot(row)
        self._snapshot = (row, snap)
        return snap

    def history(self) -> np.ndarray:
        rows = list(self._history)
        return np.array(rows) if rows else np.zeros((0, len(self.columns)))

    @property
    def recording_name(self) -> str | None:
        return self._writer.path.name if self._writer else None

    def recordings_being_written(self) -> set[str]:
        """The flight's recording and any whose writer is still writing its last rows."""
        return {w.path.name for w in [self._writer, *list(self._closing)] if w is not None and (w is self._writer or w.alive)}

    # ------------------------------------------------------------ the loop
    def check_storage(self) -> None:
        """Raise StorageError unless the recordings folder exists, is writable and has min_free_bytes."""
        folder = self.recordings_dir
        try:
            folder.mkdir(parents=True, exist_ok=True)
            free = shutil.disk_usage(folder).free
        except OSError as e:
            raise _storage_error(folder, e) from None
        if free < self.min_free_bytes:
            raise StorageError(507, f"recordings folder {folder}: {free / 1e6:.1f} MB free, a flight needs at "
                                    f"least {self.min_free_bytes / 1e6:.0f} MB; free some space and arm again")
        if not os.access(folder, os.W_OK | os.X_OK):
            raise StorageError(503, f"recordings folder {folder} is not writable")

    def probe_storage(self) -> str | None:
        """The storage error in force, re-checked (at most every STORAGE_PROBE_S) so it clears on its own."""
        if self.storage_error and self._writer is None:
            now = time.monotonic()
            if now - self._storage_checked >= STORAGE_PROBE_S:
                self._storage_checked = now
                try:
                    self.check_storage()
                    probe = self.recordings_dir / ".write-probe"
                    probe.write_bytes(b"x" * 4096)
                    probe.unlink()
                    self.storage_error = None
                except OSError:
                    pass
        return self.storage_error

    def _new_writer(self, mission_name: str, gains: GainsConfig) -> BackgroundRecorder:
        self.check_storage()
        stem = _dt.datetime.now().strftime("%Y%m%d-%H%M%S") + f"_{mission_name}"
        if self.tag_recordings and self.name:
            stem += f"_{self.name}"
        name = f"{stem}{RECORDING_SUFFIX}"
        k = 1
        while (self.recordings_dir / name).exists():
            name = f"{stem}_{k}{RECORDING_SUFFIX}"
            k += 1
        meta = {"vehicle": self.vehicle.sim.vehicle.name, "source": self.kind, "rate_hz": f"{1 / self.dt:g}",
                "mission": mission_name, "controller": gains.controller,
                **({"vehicle_name": self.name} if self.name else {}),
                "gains": gains_header(gains),
                "started": _dt.datetime.now().isoformat(timespec="seconds")}
        try:
            return BackgroundRecorder(self.recordings_dir / name, self.columns, meta, flush_s=RECORDING_FLUSH_S)
        except OSError as e:
            (self.recordings_dir / name).unlink(missing_ok=True)
            raise _storage_error(self.recordings_dir, e) from None

    def _close_recording(self) -> None:
        """Hand the recording its end; its thread writes the last batch (never waited for on the loop)."""
        if self._writer:
            self._writer.close(timeout_s=0)
            self._closing.append(self._writer)
            self._writer = None

    def _check_recorders(self) -> None:
        """A write error of the recording (or of one finishing) becomes the storage error; finished ones go."""
        for w in [self._writer, *self._closing]:
            if w is not None and w.error:
                self.storage_error = f"recording to {self.recordings_dir} stopped: {w.error}"
                self.storage_status = 507 if w.errno in NO_SPACE else 503
                if w is self._writer:
                    self._close_recording()
        self._closing = [w for w in self._closing if w.alive]

    def _drain(self) -> None:
        while True:
            try:
                fn, fut = self._queue.get_nowait()
            except queue.Empty:
                return
            try:
                fut.set_result(fn())
            except Exception as e:  # noqa: BLE001 - the caller sees it
                fut.set_exception(e)

    def _record(self, row: np.ndarray) -> None:
        if self._closing or (self._writer is not None and self._writer.error):
            # disk full or gone: keep flying, say so (cleared when storage works again)
            self._check_recorders()
        w = self._writer
        if w is None:
            return
        w.put(row)
        st = int(row[self.col["fsm_state"]])
        if st in (ST_LANDED, ST_ABORTED):
            if self._tail_ticks < 0:
                self._tail_ticks = int(self.record_tail_s / self.dt)
            self._tail_ticks -= 1
            if self._tail_ticks == 0:
                self._close_recording()

    def tick_once(self) -> np.ndarray:
        """One loop iteration without the clock (the thread calls this; tests may too)."""
        self._drain()
        if self.feeder is not None:
            self.feeder.step(self.vehicle, self.vehicle.measured())
        row = self.vehicle.tick()
        for mon in self.monitors:
            mon(self, row)
        self._record(row)
        if self.timing.ticks % HISTORY_DECIMATION == 0:
            self._history.append(row)
        self._row = row
        if self.sink is not None:
            self.sink(row)
        return row

    def _make_snapshot(self, row: np.ndarray) -> dict:
        extras = {}
        for mon in self.monitors:
            extras.update(getattr(mon, "telemetry", dict)())
        return telemetry_snapshot(row, self.col, self.telemetry_fields, source=self.source, kind=self.kind,
                                  name=self.name, mission=self.mission_name, recording=self.recording_name,
                                  link=self.vehicle.health(), extras=extras)

    def _run(self) -> None:
        try:
            self.tick_once()            # the first tick loads the compiled code: not a timed tick
            if self.realtime and self.period == self.dt:
                # after that first tick (a cold compile is seconds of CPU), and at real speed only: a
                # loop asked to run faster than it can never sleeps, and a real-time thread that never
                # sleeps would take its core from everything else
                self.priority = deadlines.raise_priority(self.realtime_priority)
            if self.full_gc_every_s:
                deadlines.install(self.full_gc_every_s)
            self.running.set()
            next_t = time.monotonic()
            if self.realtime:
                next_t = deadlines.first_deadline(self.period, next_t)
                time.sleep(max(0.0, next_t - time.monotonic()))
            while not self._stop.is_set():
                start = time.monotonic()
                late = max(0.0, start - next_t)
                self.tick_once()
                self.timing.add(time.monotonic() - start, late)
                deadlines.after_tick(time.monotonic())
                next_t += self.period
                if self.realtime:
                    now = time.monotonic()
                    if now - next_t > 5 * self.period:
                        # far behind (debugger, suspended machine): resynchronise, counting what was dropped
                        self.timing.skip(int((now - next_t) / self.period))
                        next_t = now
                    elif next_t > now:
                        time.sleep(next_t - now)
        except Exception as e:  # noqa: BLE001 - the loop must report, not vanish
            self.error = f"vehicle loop stopped: {type(e).__name__}: {e}"
            raise
        finally:
            self.running.clear()
            self._close_recording()


def _storage_error(folder: Path, e: OSError) -> StorageError:
    what = e.strerror or str(e)
    if e.errno in NO_SPACE:
        return StorageError(507, f"recordings folder {folder}: no space left ({what}); free some and arm again")
    return StorageError(503, f"recordings folder {folder} cannot be written: {what}")


def sim_vehicle_factory(sim_cfg, fsm_cfg=None, seed: int = 0):
    """make_vehicle for the embedded simulator: a fresh Flight with these waypoints and gains."""
    def make(waypoints: list[Waypoint], gains: GainsConfig, start_position=(0.0, 0.0, 0.0),
             start_yaw_rad: float = 0.0, sim=None) -> Flight:
        return Flight(sim or sim_cfg, gains, waypoints, seed=seed, fsm=fsm_cfg,
                      start_position=tuple(start_position), start_yaw_rad=start_yaw_rad)
    return make
