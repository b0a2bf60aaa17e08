"""The emulated vehicle's onboard side: command message in, one control period, telemetry message out.

It reuses `sim.flight.Flight` whole (sensors, estimator, the onboard state
machine, controllers, mixer, plant), so the emulator flies exactly the code the
simulator flies.  What the station's commands mean to it (the onboard
contract of backend/link/vehicle.py):

- the commanded point (W frame, m, rad) is the onboard machine's single
  waypoint, so with `mode` 0 (guidance source 0) the vehicle's own waypoint
  controllers fly it exactly as the simulator flies a waypoint, and its
  take-off climbs to the commanded height;
- with `mode` 1 it is also the trajectory reference (`set_reference`, with the
  velocity/acceleration feed-forward `cmd_vx` ... `cmd_az` when the layout has
  them, else zero) for the onboard trajectory follower;
- `throttle_stick` reaches the onboard machine only while the station's
  `fsm_state` is airborne (1-4): the vehicle takes off when the station does,
  not when its own clock says so;
- `land`, `abort` as the onboard inputs; the onboard link watchdog feeds
  `link_timeout` (the vehicle lands on its own when the station goes silent).

A set-point outside the lab's flyable zone (x, y outside it, or above its
ceiling; the landing's 0 m is below its floor and meant) is refused: the onboard
keeps flying the last set-point inside and counts `commands_outside_zone` (the
station checks missions against the same zone, backend/interlocks.py; this
catches a station, or a link, that sends one anyway).

Gains: with a layout that carries them (`gain:` command fields and
`gains_version`, backend/link/layout.py) the vehicle applies the carried
values whenever the version changes, between two control periods, and reports
the version in force in its telemetry; values the gains config refuses are not
applied (the old version stays reported, so the station sees no confirmation).
They stay in force across flights, as a vehicle's parameters do.

Motion capture, two ways.  With `external_mocap` (`qball emulate
--natnet-out`: the emulator's Optitrack streams NatNet to the station, as
Motive does in the lab) the vehicle has no tracker of its own, like the real
Qball: it flies on the pose the station sends up in `mocap_*` /
`mocap_valid`; a pose not renewed by a command for the layout's
`timing.pose_hold_s` counts as not tracked (so a stalled station lands the
vehicle after its motion-capture timeout rather than when the link watchdog
trips), and a lost link is a lost pose too.  Without it the emulator
plays the Optitrack onboard: the pose its simulated tracker measures is used
and sent in the telemetry, and the pose the station forwards back is recorded,
not flown on (the round trip would only add latency).  Telemetry says
`emulated = 1`.
"""
from __future__ import annotations

import math

import numpy as np
from pydantic import ValidationError

from backend.link.layout import GAINS_VERSION, Codec, LinkConfig, check_vehicle
from sim.config import ConfigError, SimConfig, load_sim_config, merge_patch
from sim.control.gains import GainsConfig, gains_for
from sim.flight import Flight
from sim.guidance.waypoints import Waypoint
from sim.guidance import waypoints as W
from sim.vehicle_protocol import Vehicle

EMULATOR_NEEDS = ("throttle_stick", "cmd_x", "cmd_y", "cmd_z", "cmd_yaw", "fsm_state")
_AIRBORNE = (W.ST_TAKEOFF, W.ST_GOTO, W.ST_HOVER, W.ST_CONT_HOVER)
_FF = ("cmd_vx", "cmd_vy", "cmd_vz", "cmd_ax", "cmd_ay", "cmd_az")
MOCAP_FIELDS = ("mocap_x", "mocap_y", "mocap_z", "mocap_roll", "mocap_pitch", "mocap_yaw")
NO_POSE = (math.nan,) * 6


class EmulatedQball(Vehicle):
    """The onboard side of an emulated vehicle (see module doc): `apply` a command, `step`, `telemetry(row)`.

    Also a `Vehicle` (sim/vehicle_protocol.py) in its own right, the onboard model flown directly: its row has
    the simulator's truth, it restarts its onboard model itself (`new_flight`), every gain applies, no link.
    """

    simulated = True
    persistent = True
    gain_paths = None
    mocap = None

    def __init__(self, link: LinkConfig, sim: SimConfig | None = None, gains=None, seed: int = 0,
                 start_position=(0.0, 0.0, 0.0), fsm=None, external_mocap: bool = False, zone=None):
        self.sim = sim or load_sim_config()
        self.zone = zone                  # backend.settings.Zone, or None: no geofence
        self.commands_outside_zone = 0
        self._last_point = None
        check_vehicle(link, self.sim)
        self.link = link
        self.commands = Codec(link.host_to_qball, link.byte_order)     # what it receives
        self.telemetry_codec = Codec(link.qball_to_host, link.byte_order)  # what it sends
        missing = [n for n in EMULATOR_NEEDS if n not in self.commands.index]
        if missing:
            raise ConfigError(f"link config '{link.name}': host_to_qball lacks {', '.join(missing)}, "
                              f"which the emulated vehicle needs")
        self.external_mocap = external_mocap
        if external_mocap:
            missing = [n for n in MOCAP_FIELDS + ("mocap_valid",) if n not in self.commands.index]
            if missing:
                raise ConfigError(f"link config '{link.name}': host_to_qball lacks {', '.join(missing)}: a vehicle "
                                  f"without its own tracker needs the pose sent up the link")
        self._gains, self._seed, self._fsm, self.flights = gains or gains_for(self.sim.vehicle), seed, fsm, 0
        self.gain_fields = [(self.commands.index[n], path) for n, path in link.gain_fields.items()]
        self._i_gains_version_rx = self.commands.index.get(GAINS_VERSION)
        self.gains_version = 0                 # the change in force (0: the vehicle's own gains)
        self._gains_judged = 0                 # the last version looked at (a refused one is not retried)
        self.gains_refused = 0
        self.flight = self._new_flight(tuple(start_position))
        self.dt = self.flight.dt
        self.log_layout = self.flight.log_layout
        self.columns = self.flight.columns
        col = {n: i for i, n in enumerate(self.columns)}
        self._i_lost_row = col["flag_mocap_lost"]
        ci = self.commands.index
        self._c = {n: ci.get(n) for n in ("throttle_stick", "cmd_x", "cmd_y", "cmd_z", "cmd_yaw", "mode",
                                          "land", "abort", "fsm_state", "mocap_valid") + _FF + MOCAP_FIELDS}
        # telemetry: each field from the log row, or a value only the emulator knows
        src, nan_fill, unknown = [], [], []
        for f in link.qball_to_host.fields:
            if f.name in col:
                src.append(col[f.name])
            elif f.name in ("emulated", "mocap_valid", GAINS_VERSION):
                src.append(0)       # filled below
            elif f.nan_ok:
                src.append(0)
                nan_fill.append(len(src) - 1)
            else:
                unknown.append(f.name)
        if unknown:
            raise ConfigError(f"link config '{link.name}': the emulator cannot produce telemetry field(s) "
                              f"{', '.join(unknown)} (mark them nan_ok to send NaN)")
        self._src = np.array(src, dtype=int)
        self._nan = np.array(nan_fill, dtype=int)
        ti = self.telemetry_codec.index
        self._i_emulated, self._i_valid = ti.get("emulated"), ti.get("mocap_valid")
        self._i_gains_version = ti.get(GAINS_VERSION)
        self.last_command: np.ndarray | None = None
        self._since_command = 0.0
        self.commands_applied = 0

    def _new_flight(self, start_position) -> Flight:
        """The onboard model started afresh, on the floor where the vehicle is (a new seed per flight)."""
        f = Flight(self.sim, self._gains, [Waypoint(start_position[0], start_position[1], 0.0)],
                   seed=self._seed + self.flights, land_at_end=False, fsm=self._fsm,
                   start_position=(start_position[0], start_position[1], 0.0))
        if self.external_mocap:
            f.set_mocap(NO_POSE, False)      # no pose until the station sends one
        self.flights += 1
        return f

    def apply(self, values: np.ndarray) -> None:
        """Take one (accepted) command message into the onboard inputs."""
        c = self._c
        g = lambda name, default=0.0: values[c[name]] if c[name] is not None else default  # noqa: E731
        station_state = int(round(g("fsm_state")))
        if self.flight.state in (W.ST_LANDED, W.ST_ABORTED) and station_state == W.ST_INIT:
            # the station armed a new flight after this one ended: restart the onboard model, as an
            # operator re-runs the Qball's QuaRC model between flights
            x = self.flight.x
            self.flight = self._new_flight((float(x[0]), float(x[1])))
        f = self.flight
        f.set_input("throttle", g("throttle_stick") if station_state in _AIRBORNE else 0.0)
        f.set_input("guidance", g("mode"))
        f.set_input("land", g("land"))
        f.set_input("abort", g("abort"))
        pos = (g("cmd_x"), g("cmd_y"), g("cmd_z"))
        yaw = g("cmd_yaw")
        if not self._in_zone(pos):
            # the set-point only: throttle, land and abort above still apply
            self.commands_outside_zone += 1
            x = f.x
            pos, yaw = self._last_point or ((float(x[0]), float(x[1]), float(x[2])), yaw)
        self._last_point = (pos, yaw)
        f.set_reference(pos, (g("cmd_vx"), g("cmd_vy"), g("cmd_vz")), (g("cmd_ax"), g("cmd_ay"), g("cmd_az")), yaw)
        f.wps[0, :4] = (pos[0], pos[1], pos[2], yaw)     # take-off climbs to the commanded height
        if self.external_mocap:
            pose = [g(n, math.nan) for n in MOCAP_FIELDS]
            f.set_mocap(pose, g("mocap_valid") > 0.5 and all(math.isfinite(v) for v in pose))
        self._take_gains(values)
        self._since_command = 0.0
        self.last_command = values
        self.commands_applied += 1

    def _in_zone(self, pos) -> bool:
        z = self.zone
        if z is None:
            return True
        x, y, h = pos
        return z.x_m[0] <= x <= z.x_m[1] and z.y_m[0] <= y <= z.y_m[1] and h <= z.height_m[1]

    def _take_gains(self, values: np.ndarray) -> None:
        if self._i_gains_version_rx is None:
            return
        version = int(values[self._i_gains_version_rx])
        if version == self._gains_judged or version <= 0:
            return
        self._gains_judged = version
        patch: dict = {}
        for i, path in self.gain_fields:
            node = patch
            *head, leaf = path.split(".")
            for k in head:
                node = node.setdefault(k, {})
            node[leaf] = float(values[i])
        try:
            new = GainsConfig.model_validate(merge_patch(self._gains.model_dump(), patch))
        except ValidationError:
            self.gains_refused += 1          # not in force, not confirmed: the station times out and says so
            return
        self._gains = new
        self.flight.set_gains(new)
        self.gains_version = version

    def no_command(self) -> None:
        """This period brought no new command, so no new pose: held up to `pose_hold_s`, then not tracked."""
        self._since_command += self.flight.dt
        if self.external_mocap and self._since_command > self.link.timing.pose_hold_s:
            self.flight.inp[W.IN_MOCAP + 6] = 0.0

    def set_link_ok(self, ok: bool) -> None:
        self.flight.set_input("link_timeout", 0.0 if ok else 1.0)
        if not ok and self.external_mocap:
            self.flight.set_mocap(NO_POSE, False)        # the pose came over the link: it is gone with it

    def step(self) -> np.ndarray:
        """One control period of the vehicle; its log row (`columns`)."""
        return self.flight.tick()

    # ------------------------------------------------------------ the Vehicle surface (the onboard model's)
    @property
    def t(self) -> float:
        return self.flight.t

    @property
    def state(self) -> int:
        return self.flight.state

    def tick(self) -> np.ndarray:
        return self.step()

    def set_input(self, name: str, value: float) -> None:
        self.flight.set_input(name, value)

    def set_waypoints(self, waypoints: list[Waypoint]) -> None:
        self.flight.set_waypoints(waypoints)

    def set_gains(self, gains: GainsConfig) -> None:
        """The onboard gains, in force from the next period and across flights (as a carried change is)."""
        self._gains = gains
        self.flight.set_gains(gains)

    def set_reference(self, pos, vel, acc, yaw: float) -> None:
        self.flight.set_reference(pos, vel, acc, yaw)

    def set_land_at_end(self, on: bool) -> None:
        self.flight.set_land_at_end(on)

    def new_flight(self, waypoints: list[Waypoint]) -> None:
        """The onboard model restarted where the vehicle is (as after a landing), flying these waypoints."""
        x = self.flight.x
        self.flight = self._new_flight((float(x[0]), float(x[1])))
        if waypoints:
            self.flight.set_waypoints(waypoints)

    def measured(self) -> np.ndarray:
        return self.flight.measured()

    def health(self) -> None:
        """The onboard side has no station link of its own (the runner's endpoint is the link)."""
        return None

    def close(self) -> None:
        """Nothing to release: the runner owns the stream."""

    def telemetry(self, row: np.ndarray) -> np.ndarray:
        v = row[self._src]
        if self._nan.size:
            v[self._nan] = math.nan
        if self._i_emulated is not None:
            v[self._i_emulated] = 1.0
        if self._i_valid is not None:
            v[self._i_valid] = 1.0 - row[self._i_lost_row]
        if self._i_gains_version is not None:
            v[self._i_gains_version] = self.gains_version
        return v
