"""The closed-loop lockstep batch (sim/lockstep.py, sim/flightspec.py): each vehicle flies the flight it flies alone."""
import math

import numpy as np
import pytest

from sim import layout as L
from sim.lockstep import Lockstep
from sim.config import CONFIG_DIR
from sim.flightspec import FlightSpec, fly_specs, resolve
from sim.guidance import waypoints as W
from sim.mission import FLY_THROTTLE, WaypointMission
from sim.recording import Recording
from sim.scenario import mission_flight, mission_metrics

DURATION_S = 30.0


def fly_alone(spec: FlightSpec, duration_s: float):
    """The spec flown by one Flight, as `qball sim` flies a mission: (recording, the flight)."""
    mission, sim, gains = resolve(spec)
    f = mission_flight(mission, sim, gains, spec.seed, spec.battery_soc)
    rows = []
    for ticks, throttle in mission.throttle_phases(duration_s, f.dt):
        f.set_input("throttle", throttle)
        rows.append(f.run(ticks * f.dt))
    return Recording.from_array(f.columns, np.vstack(rows)), f, mission


SPECS = [
    FlightSpec(mission="scenario1", seed=11, record_every=7),
    FlightSpec(mission="scenario1", seed=12, effects={"motor_gain_mismatch": {"d3": -0.07}}, battery_soc=0.6),
    FlightSpec(mission="scenario1", seed=13, wind={"fx_n": 0.15, "fy_n": -0.1, "gust_std_n": 0.03}, noise_scale=2.0),
]


@pytest.fixture(scope="module")
def batch_and_alone():
    return fly_specs(SPECS, DURATION_S), [fly_alone(s, DURATION_S) for s in SPECS]


def test_three_different_vehicles_fly_as_they_fly_alone(batch_and_alone):
    metrics, alone = batch_and_alone
    for spec, m, (rec, f, mission) in zip(SPECS, metrics, alone):
        ref = mission_metrics(mission, rec)
        assert ref["max_cross_track_error_m"] is not None
        assert m["max_cross_track_error_m"] == pytest.approx(ref["max_cross_track_error_m"], rel=1e-12, abs=1e-15)
        assert m["rms_cross_track_error_m"] == pytest.approx(ref["rms_cross_track_error_m"], rel=1e-12, abs=1e-15)
        assert m["final_fsm_state"] == ref["final_fsm_state"]
        # the final state is the Flight's, bit for bit
        assert m["final_position_m"] == list(f.x[L.X:L.Z + 1])
        assert m["energy_used_j"] == f.x[L.E] - (1.0 - spec.battery_soc) * f.p[L.E_CAP]
        # waypoint arrivals, tilt and height from the recording
        st, wp = rec["fsm_state"], rec["wp_index"]
        for k, t_arr in enumerate(m["waypoint_arrival_s"]):
            hit = np.flatnonzero((st == W.ST_HOVER) & (wp == k))
            assert (t_arr is None) == (hit.size == 0)
            if hit.size:
                assert t_arr == rec["t"][hit[0]]
        assert m["waypoint_arrival_s"][0] is not None
        flying = (st >= W.ST_TAKEOFF) & (st <= W.ST_LANDING)
        tilt = np.degrees(np.arccos(np.cos(rec["true_roll"][flying]) * np.cos(rec["true_pitch"][flying])))
        assert m["max_tilt_deg"] == pytest.approx(tilt.max(), abs=1e-9)
        assert m["max_height_m"] == rec["true_z"].max()
        assert m["flown_s"] == m["duration_s"] == pytest.approx(DURATION_S)
    # the three differ (seeds, effects, wind): a lockstep batch is not one flight three times
    assert len({m["max_cross_track_error_m"] for m in metrics}) == 3


def test_decimated_log_is_every_kth_row_of_the_single_flight(batch_and_alone):
    metrics, alone = batch_and_alone
    rec, _, _ = alone[0]
    kept = metrics[0]["recording"]
    assert len(kept) == math.ceil(len(rec) / 7)
    for name in rec.names:
        assert np.array_equal(kept[name], rec[name][::7], equal_nan=True), name
    assert "recording" not in metrics[1]


def test_a_landed_vehicle_stops_costing_ticks():
    """Land at the mission's end: the vehicle rests on the floor, the lockstep batch stops it there; its metrics
    up to then are those of the flight flown alone to the full length."""
    mission = WaypointMission(name="hop", waypoints=[{"x_m": 0.0, "y_m": 0.0, "height_m": 0.4, "wait_s": 1.0},
                                                     {"x_m": 0.3, "y_m": 0.0, "height_m": 0.4, "wait_s": 1.0}],
                              duration_s=40.0, land_at_end=True)
    spec = FlightSpec(mission=mission, seed=5)
    m, = fly_specs([spec])
    assert m["final_state"] == "landed" and m["land_reason"] == "mission_end"
    assert m["flown_s"] < m["duration_s"] == 40.0
    assert m["final_position_m"][2] == 0.0 and m["final_speed_m_s"] == 0.0
    rec, f, _ = fly_alone(spec, 40.0)
    ref = mission_metrics(mission, rec)
    assert m["max_cross_track_error_m"] == pytest.approx(ref["max_cross_track_error_m"], rel=1e-12)
    assert m["rms_cross_track_error_m"] == pytest.approx(ref["rms_cross_track_error_m"], rel=1e-12)
    assert ref["final_fsm_state"] == W.ST_LANDED
    assert m["final_position_m"] == list(f.x[L.X:L.Z + 1])     # it did not move after the lockstep batch stopped it


def test_a_lockstep_batch_of_hovering_vehicles_holds_the_hover_height():
    """Ten seeds, the hover mission (0.5 m): after take-off every one holds 0.5 m (true height) and is still."""
    specs = [FlightSpec(mission="hover", seed=s) for s in range(10)]
    mission, sim, gains = resolve(specs[0])
    dt = sim.settings.dt_s
    flights = [mission_flight(mission, sim, gains, s.seed) for s in specs]
    batch = Lockstep(flights, [int(25.0 / dt)] * 10, [[(0, "throttle", FLY_THROTTLE)]] * 10)
    batch.run(int(15.0 / dt))
    z = []
    while not batch.done:
        batch.run(20)
        z.append(batch.plant[0][:, L.Z].copy())
    z = np.array(z)
    assert np.all(np.abs(z - 0.5) < 0.02)                       # the sonar loop's band, m
    assert np.all(np.abs(z.mean(axis=0) - 0.5) < 0.005)
    assert np.all(np.linalg.norm(batch.plant[0][:, L.VX:L.VZ + 1], axis=1) < 0.05)
    assert len({float(v) for v in z[-1]}) == 10                 # ten different noise streams


def test_a_heavier_vehicle_needs_more_thrust():
    """Hover of a vehicle 20 % heavier: each rotor gives m g / 4, and the electrical power above idle is
    c * sum F^1.5 (sim/dynamics.py, momentum theory), so it grows as 1.2^1.5 = 1.315."""
    nominal = resolve(FlightSpec(mission="hover"))
    m0 = nominal[1].vehicle.mass_kg
    heavy = resolve(FlightSpec(mission="hover", effects={"mass_error": {"mass_kg": 1.2 * m0}}))
    dt = nominal[1].settings.dt_s
    flights = [mission_flight(*nominal, seed=1), mission_flight(*heavy, seed=1)]
    batch = Lockstep(flights, [int(30.0 / dt)] * 2, [[(0, "throttle", FLY_THROTTLE)]] * 2)
    batch.run(int(15.0 / dt))
    e0 = batch.plant[0][:, L.E].copy()
    batch.run()
    p = batch.plant[1]
    rotor_power = (batch.plant[0][:, L.E] - e0) / 15.0 - p[:, L.P_IDLE]
    assert rotor_power[1] / rotor_power[0] == pytest.approx(1.2 ** 1.5, rel=0.01)
    # and the motors run faster: the mean motor state is higher
    assert np.mean(batch.plant[0][1, L.V1:L.V1 + 4]) > np.mean(batch.plant[0][0, L.V1:L.V1 + 4])


def test_bad_specs_are_refused_naming_the_field():
    with pytest.raises(ValueError, match="unknown effect 'weak_rotor'"):
        FlightSpec(mission="hover", effects={"weak_rotor": {"d1": 0.1}})
    with pytest.raises(ValueError, match=r"effects.motor_gain_mismatch: unknown parameter\(s\) d9"):
        resolve(FlightSpec(mission="hover", effects={"motor_gain_mismatch": {"d9": 0.1}}))
    with pytest.raises(ValueError, match="battery_soc"):
        FlightSpec(mission="hover", battery_soc=1.5)
    with pytest.raises(ValueError, match="unknown mission 'nowhere'"):
        resolve(FlightSpec(mission="nowhere"))


def test_a_lockstep_batch_starts_from_unflown_flights():
    mission, sim, gains = resolve(FlightSpec(mission="hover"))
    f = mission_flight(mission, sim, gains)
    f.run(0.01)
    with pytest.raises(ValueError, match="unflown"):
        Lockstep([f], [10])


def test_lockstep_groups_are_split_to_bound_memory(monkeypatch):
    """More vehicles (or kept rows) than one lockstep batch holds: several lockstep groups, the same flights, in order."""
    import sim.flightspec as F
    specs = [FlightSpec(mission="hover", seed=s, record_every=4 if s == 2 else 0) for s in range(5)]
    whole = fly_specs(specs, 3.0)
    monkeypatch.setattr(F, "LOCKSTEP_MAX_VEHICLES", 2)
    split = fly_specs(specs, 3.0)
    for a, b in zip(whole, split):
        assert {k: v for k, v in a.items() if k != "recording"} == {k: v for k, v in b.items() if k != "recording"}
    assert np.array_equal(whole[2]["recording"]["true_z"], split[2]["recording"]["true_z"])
    assert [m["seed"] for m in split] == list(range(5))
    with pytest.raises(ValueError, match="duration_s"):
        fly_specs(specs, -1.0)


def test_two_airframes_in_one_lockstep_batch():
    """A Qball-X4 and a Crazyflie 2.1 (other mass, rotors, sensors, gains) side by side: each flies its own flight."""
    specs = [FlightSpec(mission="hover", seed=3, record_every=1),
             FlightSpec(mission="hover", seed=3, vehicle=str(CONFIG_DIR / "vehicle" / "crazyflie21.yaml"), record_every=1)]
    metrics = fly_specs(specs, 12.0)
    assert [m["vehicle"] for m in metrics] == ["qball_x4", "crazyflie21"]
    for spec, m in zip(specs, metrics):
        rec, _, _ = fly_alone(spec, 12.0)
        for name in ("true_z", "pwm1", "mocap_x", "fsm_state"):
            assert np.array_equal(m["recording"][name], rec[name], equal_nan=True), name
        assert m["waypoint_arrival_s"][0] is not None and abs(m["final_position_m"][2] - 0.5) < 0.05
    assert metrics[0]["energy_used_j"] > 10 * metrics[1]["energy_used_j"]     # 1.4 kg against 27 g
