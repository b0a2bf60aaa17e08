"""The emulator process: an `EmulatedQball` on a QuaRC stream, ticked at 200 Hz real time.

Each period (dt / rate_factor of wall time): take the newest accepted command
message, judge the onboard link watchdog (no valid command for
`timing.watchdog_s` / rate_factor -> `link_timeout`), run one control period,
send its telemetry (queued mode: one message per period, as the Qball's
Stream Client does), record, sleep to the next deadline.  The simulation runs
from start-up whether or not a station is connected, like a powered vehicle
sitting on the floor.

Either role: `--connect` (the thesis' setup: the onboard model is the stream
client, reconnecting with backoff) or `--listen` (the station connects).
"""
from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import numpy as np

from backend.emulator.onboard import EmulatedQball
from backend.link.layout import LinkConfig
from backend.link.pacing import PacedLoop
from backend.recorder import BackgroundRecorder
from backend.link.stream import StreamEndpoint
from backend.link.watchdog import Watchdog
from sim.config import SimConfig, load_sim_config


class Emulator:
    def __init__(self, role: str, uri: str, link: LinkConfig, sim: SimConfig | None = None, gains=None,
                 seed: int = 0, rate_factor: float = 1.0, record_path: str | Path | None = None,
                 start_position=(0.0, 0.0, 0.0), mocap_out=None, zone=None):
        if not rate_factor > 0:
            raise ValueError(f"rate_factor must be > 0 (got {rate_factor})")
        self.sim = sim or load_sim_config()
        self.link, self.seed, self.rate_factor = link, seed, float(rate_factor)
        # with an Optitrack of its own (mocap_out, a backend.emulator.natnet_out.MocapOut) streaming to the
        # station, the vehicle flies on the pose the station sends back up, as the real Qball does
        self.mocap_out = mocap_out
        self.onboard = EmulatedQball(link, self.sim, gains, seed, start_position, external_mocap=mocap_out is not None,
                                     zone=zone)
        # load the compiled tick before the clock starts (the first call of a numba function costs ~0.1 s)
        EmulatedQball(link, self.sim, gains, seed, start_position).step()
        self.dt = self.sim.settings.dt_s
        self.endpoint = StreamEndpoint(role, uri, self.onboard.commands, self.onboard.telemetry_codec,
                                       link.timing, tx_rate_hz=None, name=f"emulator-{role}")
        self.watchdog = Watchdog(link.timing.watchdog_s / self.rate_factor)
        self.loop = PacedLoop(self.dt / self.rate_factor, link.timing.loop_max_lag_s)
        self.ticks = 0
        self._seq = 0
        self._link_ok = False
        self._cmd_names = self.onboard.commands.names
        self._cmd = np.full(len(self._cmd_names), math.nan)
        self.recorder = None
        if record_path is not None:
            names = list(self.onboard.columns) + [f"rx_{n}" for n in self._cmd_names] + ["link_connected", "link_ok"]
            self.recorder = BackgroundRecorder(record_path, names, {
                "vehicle": self.sim.vehicle.name, "source": "emulator", "rate_hz": f"{1.0 / self.dt:g}",
                "seed": seed, "link_layout": link.name, "link_role": role, "byte_order": link.byte_order,
                "rate_factor": f"{self.rate_factor:g}"})

    def start(self) -> "Emulator":
        self.endpoint.start()
        return self

    @property
    def port(self) -> int:
        return self.endpoint.port

    @property
    def t(self) -> float:
        return self.onboard.flight.t

    def step(self) -> np.ndarray:
        """One control period (no sleeping); returns the log row."""
        seq, values, at = self.endpoint.latest()
        self._link_ok = self.watchdog.check(at, time.monotonic())
        if seq != self._seq and values is not None:
            self._seq = seq
            self.onboard.apply(values)
            self._cmd = values
        else:
            self.onboard.no_command()
        self.onboard.set_link_ok(self._link_ok)
        row = self.onboard.step()
        if self.mocap_out is not None:
            self.mocap_out.step(row)
        connected = self.endpoint.connected
        if connected:
            self.endpoint.send(self.onboard.telemetry(row))
        if self.recorder is not None:
            self.recorder.put(np.concatenate([row, self._cmd, [float(connected), float(self._link_ok)]]))
        self.ticks += 1
        return row

    def run(self, duration_s: float | None = None, stop: threading.Event | None = None,
            status=None, status_every_s: float = 0.0) -> dict:
        """Tick in real time (x rate_factor) for duration_s simulated seconds, or until stop is set."""
        n_max = None if duration_s is None else int(round(duration_s / self.dt))
        stop = stop or threading.Event()
        next_status = time.monotonic() + status_every_s
        while not stop.is_set() and (n_max is None or self.ticks < n_max):
            self.loop.begin()
            self.step()
            if status and status_every_s > 0 and time.monotonic() >= next_status:
                status(self.status_line())
                next_status += status_every_s
            self.loop.end()
        return self.summary()

    def status_line(self) -> str:
        h = self.endpoint.health()
        return (f"t={self.t:7.2f} s state={self.onboard.flight.state} link={'ok' if self._link_ok else 'LOST'} "
                f"connected={h['connected']} rx={h['rx_accepted']} rejected={h['rx_rejected']} tx={h['tx_messages']}")

    def summary(self) -> dict:
        h = self.endpoint.health()
        h.pop("events", None)
        return {"t_s": self.t, "ticks": self.ticks, "state": self.onboard.flight.state,
                "link_lost_events": self.watchdog.lost_events,
                "commands_outside_zone": self.onboard.commands_outside_zone, "skipped_periods": self.loop.skipped_periods,
                "tick_work": self.loop.work.summary(), "tick_interval": self.loop.interval.summary(),
                "link": h, "natnet": self.mocap_out.server.health() if self.mocap_out else None}

    def close(self) -> None:
        self.endpoint.close()
        if self.mocap_out is not None:
            self.mocap_out.close()
        if self.recorder is not None:
            self.recorder.close()
