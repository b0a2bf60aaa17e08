"""The emulated lab's Optitrack: the vehicle's true pose as Motive would stream it (`qball emulate --natnet-out`).

Each control period the emulator hands the true pose (its log row's `true_*`
columns, W frame) to `MocapOut.step`; at the tracker's rate it publishes the
pose of `latency_s` ago with its noise, height scale/offset and dropouts,
converted to Motive's frame (the lab's `frame:` inverted) as a NatNet frame.
Rate, latency, noise and dropouts are the vehicle's sensor config (`mocap:` in
configs/sensors/), the numbers the simulator's own tracker uses, so the lab
loop and the simulator see the same Optitrack.  The clock stamps say how old
the sample is (mid-exposure = now - latency), as Motive's do.
"""
from __future__ import annotations

import collections
import time

import numpy as np

from backend.natnet import protocol as P
from backend.natnet.config import FrameConversion, parse_address
from backend.natnet.server import NatNetJoin, NatNetServer
from sim.config import MocapConfig

POSE_COLUMNS = ("true_x", "true_y", "true_z", "true_roll", "true_pitch", "true_yaw")


class MocapOut:
    def __init__(self, server: NatNetServer, conversion: FrameConversion, mocap: MocapConfig, columns,
                 dt: float, noise: bool = True, seed: int = 0, rate_factor: float = 1.0):
        self.server, self.conversion, self.mc = server, conversion, mocap
        self.dt, self.rate_factor = dt, rate_factor
        self.decim = max(1, int(round(1.0 / (mocap.rate_hz * dt))))
        self.delay = int(round(mocap.latency_s / dt))
        self._hist: collections.deque = collections.deque(maxlen=self.delay + 1)
        self._i = [list(columns).index(c) for c in POSE_COLUMNS]
        self._noise = 1.0 if noise else 0.0
        self._rng = np.random.default_rng(seed + 7919)      # its own stream: the simulator's noise is unchanged
        sample_s = self.decim * dt
        self._p_lose = min(1.0, mocap.dropout_rate_hz * sample_s)
        self._p_regain = 1.0 if mocap.dropout_duration_s <= 0 else min(1.0, sample_s / mocap.dropout_duration_s)
        self._lost = False
        self._k = 0
        self.frame = 0
        self.enabled = True

    def step(self, row: np.ndarray) -> None:
        self._hist.append(row[self._i].copy())
        k = self._k
        self._k += 1
        if k % self.decim or not self.enabled:
            return
        pose = self._hist[0].copy()          # delay + 1 samples back: latency_s ago (the oldest held)
        r = self._rng.standard_normal(6)
        pose[:3] += self._noise * self.mc.position_noise_std_m * r[:3]
        pose[3:] += self._noise * self.mc.attitude_noise_std_rad * r[3:]
        pose[2] = self.mc.height_scale * pose[2] + self.mc.height_offset_m
        u = self._rng.random()
        self._lost = (u >= self._p_regain) if self._lost else (u < self._p_lose)
        pos, quat = self.conversion.from_w(pose[:3], tuple(pose[3:]))
        now = time.monotonic()
        clock = self.server.cfg.emulator.clock_hz
        tx = int(now * clock)
        mid = int((now - self.mc.latency_s / self.rate_factor) * clock)
        self.frame += 1
        body = P.RigidBodySample(self.server.body.id, pos, quat, mean_error_m=self.mc.position_noise_std_m,
                                 tracking_valid=not self._lost)
        self.server.publish(P.FrameOfData(self.frame, [body], timestamp_s=k * self.dt, stamp_mid_exposure=mid,
                                          stamp_data_received=mid, stamp_transmit=tx))

    def close(self) -> None:
        self.server.close()


def rigid_body(natnet_cfg, body_id: int | None = None, name: str | None = None) -> P.RigidBodyDescription:
    """The emulated vehicle's rigid body: the config's (emulator.rigid_body_name, rigid_body_id), or id `body_id`
    named `name` (default: the config's name with the id, e.g. Qball2)."""
    em = natnet_cfg.emulator
    body_id = em.rigid_body_id if body_id is None else int(body_id)
    if name is None:
        name = em.rigid_body_name if body_id == em.rigid_body_id else f"{em.rigid_body_name}{body_id}"
    return P.RigidBodyDescription(name, body_id)


def natnet_out(host_port: str, natnet_cfg, sim, columns, seed: int, rate_factor: float,
               multicast: bool | None = None, body: P.RigidBodyDescription | None = None,
               join: bool = False) -> MocapOut:
    """The tracker of `--natnet-out HOST:PORT` (port 0: any free port), its server started; with `join`, of
    `--natnet-join HOST:PORT`: the body streamed through the server another emulator runs there."""
    what = "--natnet-join" if join else "--natnet-out"
    host, port = parse_address(host_port, None, what)
    body = body or rigid_body(natnet_cfg)
    if join:
        if not port:
            raise ValueError(f"{what} {host_port}: name the port of the emulator whose Optitrack to join")
        server = NatNetJoin(host, port, natnet_cfg, body)
    else:
        server = NatNetServer(host, port, natnet_cfg, multicast, body).start()
    return MocapOut(server, FrameConversion(natnet_cfg.frame), sim.sensors.mocap, columns, sim.settings.dt_s,
                    noise=sim.sensors.noise, seed=seed, rate_factor=rate_factor)
