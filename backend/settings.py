"""Server settings (`configs/server.yaml`), typed."""
from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, field_validator, model_validator

from sim.config import CONFIG_DIR, _Strict, load


class Zone(_Strict):
    x_m: tuple[float, float]
    y_m: tuple[float, float]
    height_m: tuple[float, float]

    @model_validator(mode="after")
    def _ordered(self):
        for k in ("x_m", "y_m", "height_m"):
            lo, hi = getattr(self, k)
            if not lo < hi:
                raise ValueError(f"{k}: {lo} must be below {hi}")
        return self


class LabBounds(_Strict):
    x: tuple[float, float]
    y: tuple[float, float]
    z: tuple[float, float]


class ViewSettings(_Strict):
    trail_s: float = Field(gt=0, le=600)
    update_hz: float = Field(gt=0, le=120, description="the 3D view's scene updates in its 'full' mode, Hz")
    low_rate_hz: float = Field(5.0, gt=0, le=120, description="... in its 'low rate' mode, Hz (a software-rendered "
                                                               "browser keeps up)")
    trail_hz: float = Field(5.0, gt=0, le=120, description="the trails are sent again at most this often, Hz")
    lab_bounds_m: LabBounds


class ConsoleMemory(_Strict):
    """What the station keeps for its consoles (backend/station_log.py), so a reload loses nothing."""

    history_s: float = Field(300.0, gt=0, le=3600, description="telemetry kept for a reloaded page, s")
    history_rate_hz: float = Field(10.0, gt=0, le=50, description="... sampled this often from the snapshots, Hz")
    events_kept: int = Field(1000, ge=10, le=100_000, description="messages kept (every vehicle's)")


class VehicleLink(_Strict):
    """A real vehicle's QuaRC link (`qball serve --vehicle-kind qball`); the i-th `--link` (with `--link-role`,
    `--link-peer`, `--link-layout`) fills or replaces the i-th vehicle's."""
    uri: str = Field(description="QuaRC URI, e.g. tcpip://localhost:18005 (--link)")
    role: Literal["server", "client"] = Field("server", description="server: listen for the vehicle (the thesis' "
                                              "host model); client: connect to it (--link-role)")
    peer: str | None = Field(None, description="the vehicle's address, the only client a server link accepts; "
                                               "needed when it listens beyond loopback (--link-peer)")
    layout: Path | None = Field(None, description="link layout YAML (default configs/link/; --link-layout)")

    @field_validator("uri")
    @classmethod
    def _uri(cls, v):
        from backend.link.uri import parse_uri
        parse_uri(v, allow_port_zero=True)       # UriError is a ValueError: the field's message
        return v

    def endpoint(self) -> tuple[str, str, int]:
        """What two vehicles may not share: a server's port (any address), a client's host and port."""
        from backend.link.uri import parse_uri
        u = parse_uri(self.uri, allow_port_zero=True)
        return (self.role, "" if self.role == "server" else u.host, u.port)


class VehicleSlot(_Strict):
    """One vehicle of the station (`qball serve --vehicles N` starts the first N): simulated, or with
    `--vehicle-kind qball` the real one at the end of its `link`, tracked as its `natnet_body`."""
    name: str = Field(pattern=r"^[A-Za-z][A-Za-z0-9_-]{0,31}$",
                      description="the name the routes take (?vehicle=NAME) and its recordings carry")
    start_position_m: tuple[float, float, float] = Field((0.0, 0.0, 0.0),
                                                         description="where it stands before its first flight, W")
    vehicle_file: Path | None = Field(None, description="its vehicle file (default: the station's, --vehicle)")
    link: VehicleLink | None = Field(None, description="the real vehicle's QuaRC link (--link ...)")
    natnet_body: int | str | None = Field(None, description="its rigid body in Motive, streaming id or name "
                                          "(--natnet-body; default: the NatNet config's rigid_body, first "
                                          "vehicle only)")


class Interlocks(_Strict):
    """What the station refuses or does on its own to keep a real vehicle safe (backend/interlocks.py)."""

    phase_margin_min_deg: float = Field(ge=0, le=90, description="a gain change is refused when a linearized loop "
                                                                 "has less phase margin than this, deg")
    gain_margin_min_db: float = Field(ge=0, le=40, description="... or less gain margin (up or down), dB")
    land_at_mission_end: bool = Field(description="land once the mission is flown (a mission's own land_at_end wins)")
    mission_end_hover_s: float = Field(ge=0, le=600, description="hover this long at an IDVD goal before landing, s")
    low_battery_land: bool = Field(description="land when the battery stays below the critical level "
                                               "(configs/console/health.yaml battery.critical_fraction)")
    takeoff_timeout_s: float | None = Field(20.0, gt=0, le=600, description=(
        "a take-off that has not reached its height within this long lands (a rotor or battery that cannot "
        "lift the vehicle, a height it cannot hold), s; null: no limit"))
    zone_edge_tolerance_m: float = Field(0.05, ge=0, le=0.5, description=(
        "a real vehicle's set-point at most this far outside the flyable zone goes up on its edge (a vehicle "
        "standing on the edge holds its measured position, noise included, at take-off), m"))


class ServerSettings(_Strict):
    host: str
    port: int = Field(ge=0, le=65535)
    viser_port: int = Field(ge=0, le=65535)
    data_dir: Path
    operator_token: str | None = Field(None, min_length=8)
    telemetry_rate_hz: float = Field(gt=0, le=200)
    control_lease_s: float = Field(gt=0)
    record_tail_s: float = Field(ge=0)
    flyable_zone: Zone
    view: ViewSettings
    interlocks: Interlocks
    console: ConsoleMemory = Field(default_factory=ConsoleMemory)
    allowed_hosts: list[str] = Field(default_factory=list, max_length=32,
                                     description="extra names this station answers to (Host header), "
                                                 "besides localhost, its own names and addresses")
    allowed_origins: list[str] = Field(default_factory=list, max_length=32,
                                       description="extra page origins that may send commands, "
                                                   "e.g. https://console.lab.example")
    vehicles: list[VehicleSlot] = Field(default_factory=lambda: [VehicleSlot(name="qb1")], min_length=1,
                                        max_length=8, description="the simulated vehicles, in order")
    analysis_workers: int = Field(2, ge=1, le=16, description="worker processes for planning, DOP and diagnosis "
                                                              "(backend/workers.py)")
    analysis_nice: int = Field(10, ge=0, le=19, description="their CPU niceness: below the control loop's process")
    loop_process: bool = Field(True, description="the vehicle loops, links and Optitrack client run in a process "
                               "of their own (backend/loopproc.py): the API, the view and the analyses never hold "
                               "their interpreter; false: in the server's process")
    api_nice: int = Field(5, ge=0, le=19, description="with the loops in their own process: the API process's "
                          "niceness above it (its workers' add analysis_nice), which any user may set")
    loop_realtime_priority: int | None = Field(10, ge=1, le=99, description="the vehicle loops' threads run "
                                               "real-time (SCHED_FIFO) at this priority where permitted "
                                               "(backend/deadlines.py); null: normal priority")
    full_gc_every_s: float | None = Field(120.0, ge=1, le=3600, description="the loops run Python's full garbage "
                                          "collection at most this often, between ticks (backend/deadlines.py); "
                                          "null: Python's own schedule")
    min_free_bytes: int = Field(50_000_000, ge=0, description="arm refuses when the recordings folder has "
                                                              "less free space than this")
    heavy_requests_max: int = Field(4, ge=1, le=64, description="recording plots, MCAP exports and CSV "
                                    "downloads served at once; past it a 503 (backend/heavy.py)")


    @model_validator(mode="after")
    def _distinct_vehicles(self):
        names = [v.name for v in self.vehicles]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"vehicles: the name {dup[0]} is used twice")
        check_vehicle_links(self.vehicles)
        return self


def check_vehicle_links(slots: list[VehicleSlot]) -> None:
    """Two vehicles on the same link (a server port, or a client's host and port) or the same rigid body would
    fly one vehicle's commands on the other: ValueError naming both, the field and its flag."""
    seen_link, seen_body = {}, {}
    for s in slots:
        if s.link is not None:
            key = s.link.endpoint()
            if key[2] and key in seen_link:
                raise ValueError(f"vehicles: {seen_link[key]} and {s.name} are both on link "
                                 f"{'port ' + str(key[2]) if key[0] == 'server' else s.link.uri} "
                                 f"(vehicles[].link.uri, --link): give each vehicle its own")
            seen_link[key] = s.name
        if s.natnet_body is not None:
            body = str(s.natnet_body)
            if body in seen_body:
                raise ValueError(f"vehicles: {seen_body[body]} and {s.name} are both rigid body {body} "
                                 f"(vehicles[].natnet_body, --natnet-body): give each vehicle its own")
            seen_body[body] = s.name


def load_settings(path: str | Path | None = None) -> ServerSettings:
    return load(ServerSettings, path or CONFIG_DIR / "server.yaml")
