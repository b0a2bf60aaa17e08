"""What a station session flies: the `Vehicle` protocol, and the state machine's arrays two of them share.

A session (backend/session.py) runs `tick()` at 200 Hz and talks to its vehicle
only through this surface, whatever the vehicle is: the embedded simulator
(`sim.flight.Flight`), a vehicle on the QuaRC link (`backend.link.vehicle.
LinkVehicle`) or the emulated Qball's onboard side (`backend.emulator.onboard.
EmulatedQball`).  Each of them subclasses `Vehicle` explicitly, so a missing
member fails at import, not in flight; what differs between them is said by
explicit capabilities (`simulated`, `persistent`, `gain_paths`, `mocap`,
`health()`), never found by probing for attributes.

Land and Abort are `set_input("land" | "abort", 1)`: the link sends them at
once on its safety path (backend/link/vehicle.py), the simulator applies them
at its next tick; nothing stands between the caller and the vehicle's method.
"""
from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from sim.guidance import waypoints as W

if TYPE_CHECKING:
    from sim.config import SimConfig
    from sim.control.gains import GainsConfig
    from sim.guidance.waypoints import Waypoint
    from sim.layout import Layout


@runtime_checkable
class Vehicle(Protocol):
    """The surface a session flies (see the module doc)."""

    sim: SimConfig            # the vehicle's configs: its airframe (rotors, command unit), sensors, battery
    dt: float                 # control period, s
    log_layout: Layout        # the row `tick()` returns (sim.flight.LOG_ROW for this vehicle's rotors)
    columns: list[str]        # log_layout.names(): the recording's columns
    simulated: bool           # the row's true_* columns are a simulator's truth (else NaN)
    persistent: bool          # one object for the whole session, re-armed by `new_flight` (a link); False:
    #                           the session builds a fresh vehicle for each flight from its factory
    gain_paths: tuple[str, ...] | None   # the gains the station can change on it; None: every gain
    mocap: object | None      # the station's own motion-capture client flown on, or None

    @property
    def t(self) -> float:
        """Time of the vehicle's clock, s."""

    @property
    def state(self) -> int:
        """The state machine's state (sim.guidance.waypoints.STATE_NAMES)."""

    def tick(self) -> np.ndarray:
        """One control period; its log row (`columns`), a fresh array."""

    def set_input(self, name: str, value: float) -> None:
        """An operator input: throttle | land | abort | link_timeout | guidance (sim.guidance.waypoints.INPUT_SLOTS)."""

    def set_waypoints(self, waypoints: list[Waypoint]) -> None:
        """The waypoints the state machine flies."""

    def set_gains(self, gains: GainsConfig) -> None:
        """Replace the gains at once, between two ticks."""

    def set_reference(self, pos, vel, acc, yaw: float) -> None:
        """Trajectory reference for guidance source 1 (W frame; m, m/s, m/s^2, rad)."""

    def set_land_at_end(self, on: bool) -> None:
        """The state machine lands once its last waypoint is flown (on) or hovers there (off)."""

    def new_flight(self, waypoints: list[Waypoint]) -> None:
        """Arm a new flight on this same vehicle: the state machine back to Initialize with these waypoints."""

    def measured(self) -> np.ndarray | None:
        """(2, 3) onboard position and velocity estimates in W (the planner's update switch), or None: not known."""

    def health(self) -> dict | None:
        """The link's health for the console (JSON-serialisable), or None: the vehicle has no link."""

    def close(self) -> None:
        """Release what the vehicle holds (its link, its motion-capture client); idempotent."""


class MachineArrays:
    """`t`, `state`, `set_waypoints`, `set_reference` over the state machine's arrays `fm`, `wps`, `inp`
    (sim.guidance.waypoints): the simulator runs the machine onboard, the link's station runs it itself."""

    fm: np.ndarray
    fp: np.ndarray
    inp: np.ndarray
    wps: np.ndarray

    @property
    def t(self) -> float:
        return float(self.fm[W.FM_T])

    @property
    def state(self) -> int:
        return int(self.fm[W.FM_STATE])

    def set_waypoints(self, waypoints: list[Waypoint]) -> None:
        self.wps = np.array([[w.x_m, w.y_m, w.height_m, w.heading_rad, w.wait_s] for w in waypoints],
                            dtype=float).reshape(-1, 5)

    def set_reference(self, pos, vel, acc, yaw: float) -> None:
        """Trajectory reference for guidance source 1 (W frame, m, m/s, m/s^2, rad)."""
        W.write_reference(self.inp, pos, vel, acc, yaw)

    def set_land_at_end(self, on: bool) -> None:
        self.fp[W.FP_LAND_AT_END] = 1.0 if on else 0.0
