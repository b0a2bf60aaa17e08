"""The `Vehicle` protocol (sim/vehicle_protocol.py): the simulator, the link and the emulated Qball implement it
explicitly and completely, a session flies each through it alone, and backend/ probes no vehicle's attributes."""
import inspect
import math
import re
from pathlib import Path

import pytest

from backend.emulator.onboard import EmulatedQball
from backend.link.faultpeer import RawPeer, telemetry
from backend.link.layout import load_link_config
from backend.link.vehicle import LinkVehicle
from backend.session import VehicleSession
from sim.control.gains import gains_for
from sim.flight import Flight, log_columns
from sim.guidance import waypoints as W
from sim.guidance.waypoints import Waypoint
from sim.vehicle_protocol import Vehicle

ROOT = Path(__file__).resolve().parent.parent
WAIT_S = 10.0
MEMBERS = [n for n in dir(Vehicle) if not n.startswith("_")] + list(Vehicle.__annotations__)


def _link(tmp_path):
    return LinkVehicle("server", "tcpip://127.0.0.1:0", record_path=tmp_path / "station.csv")


@pytest.fixture(params=["sim", "link", "emulator"])
def vehicle(request, tmp_path):
    v = {"sim": lambda: Flight(seed=2), "link": lambda: _link(tmp_path),
         "emulator": lambda: EmulatedQball(load_link_config(), seed=2)}[request.param]()
    yield v
    v.close()


@pytest.mark.parametrize("cls", [Flight, LinkVehicle, EmulatedQball])
def test_each_vehicle_subclasses_the_protocol_and_defines_every_method_itself(cls):
    """Explicit, and complete: no method falls back on the protocol's empty body."""
    assert Vehicle in cls.__mro__             # subclassed, not merely shaped alike
    for name in dir(Vehicle):
        if name.startswith("_"):
            continue
        own = inspect.getattr_static(cls, name)
        assert own is not inspect.getattr_static(Vehicle, name), f"{cls.__name__}.{name} is the protocol's stub"


def test_the_vehicle_surface_works(vehicle):
    v = vehicle
    assert isinstance(v, Vehicle)
    for name in MEMBERS:
        assert hasattr(v, name), name
    assert v.columns == v.log_layout.names() == log_columns(v.sim.vehicle.n_rotors)
    assert v.dt == v.sim.settings.dt_s
    v.set_waypoints([Waypoint(0.5, 0.0, 1.0), Waypoint(0.5, 0.5, 1.0)])
    v.set_gains(gains_for(v.sim.vehicle))
    v.set_reference((0.5, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0)
    v.set_input("throttle", 1.0)
    v.set_land_at_end(True)
    t0 = v.t
    rows = [v.tick() for _ in range(3)]
    assert all(r.shape == (len(v.columns),) for r in rows)
    assert v.t == pytest.approx(t0 + 3 * v.dt)
    col = {n: i for i, n in enumerate(v.columns)}
    assert rows[-1][col["t"]] == pytest.approx(t0 + 2 * v.dt)
    assert v.state == int(rows[-1][col["fsm_state"]])
    # the simulator's truth is in the row exactly when the vehicle says so
    assert math.isfinite(rows[-1][col["true_z"]]) == v.simulated
    m = v.measured()
    assert m is None if isinstance(v, LinkVehicle) else m.shape == (2, 3)
    h = v.health()
    assert (h is not None) == isinstance(v, LinkVehicle)
    assert v.gain_paths is None or isinstance(v.gain_paths, tuple)
    v.new_flight([Waypoint(0.0, 0.0, 0.5)])
    assert v.state == W.ST_INIT
    v.set_input("land", 1.0)
    v.tick()
    v.close()
    v.close()             # idempotent


def test_land_at_end_is_the_state_machines_flag(vehicle):
    fp = vehicle.flight.fp if isinstance(vehicle, EmulatedQball) else vehicle.fp
    vehicle.set_land_at_end(True)
    assert fp[W.FP_LAND_AT_END] == 1.0
    vehicle.set_land_at_end(False)
    assert fp[W.FP_LAND_AT_END] == 0.0


def test_link_land_goes_out_at_once_on_the_safety_path(tmp_path):
    """set_input('land', 1) on the link sends the land command before the next tick (nothing new in between)."""
    v = _link(tmp_path)
    peer = RawPeer.connect(v.port)
    peer.send(v.rx, telemetry(v.rx, mocap_x=0.0, mocap_y=0.0, sonar=0.1))
    assert v.wait_for(lambda: v.health()["rx_accepted"] == 1, WAIT_S)
    v.tick()
    sent = v.health()["commands"]["safety_sent"]
    v.set_input("land", 1.0)
    assert v.health()["commands"]["safety_sent"] == sent + 1
    peer.close()
    v.close()


def test_a_session_flies_the_emulated_qball_through_the_protocol(tmp_path):
    """A session with the emulated onboard model: armed, flown, recorded; no attribute it lacks is asked for."""
    link = load_link_config()
    q = EmulatedQball(link, seed=4)
    s = VehicleSession(lambda *_a, **_k: q, q._gains, tmp_path / "rec", dt=q.dt, kind="emulator", realtime=False)
    assert s.source == "sim" and "true_z" in s.telemetry_fields
    name = s.arm("hover", [Waypoint(0.0, 0.0, 0.6, 0.0, 30.0)])
    assert s.vehicle is q                     # persistent: re-armed, not rebuilt
    s.set_input("throttle", 1.0)
    for _ in range(3000):                     # 15 s
        s.tick_once()
    snap = s.snapshot()
    assert snap["fsm_state_name"] == "hover_at_waypoint" and snap["link"]["kind"] == "embedded simulator"
    assert snap["true_z"] == pytest.approx(0.6, abs=0.1)
    s.set_input("land", 1.0)
    s.stop()
    assert name.endswith(".csv.gz")


def test_backend_probes_no_vehicle_attributes():
    """Capabilities are properties of the protocol: no getattr/hasattr on a vehicle anywhere in backend/."""
    probe = re.compile(r"(getattr|hasattr)\(\s*[\w.]*vehicle\b")
    found = [f"{p.relative_to(ROOT)}:{i}" for p in (ROOT / "backend").rglob("*.py")
             for i, line in enumerate(p.read_text().splitlines(), 1) if probe.search(line)]
    assert not found, found
