"""Hover trim (sim/diagnosis/trim.py): what steady-hover rotor commands say against the same unit's good flights.

Simulated: a Crazyflie whose rotor 3 lost 10 % of its thrust is named, with the size, against two good
flights of the same vehicle (the closed loop keeps the hover level; only the commands show it).  Real
(CrazyPAD, unit E8): each good flight left out is within the others' spread, and the labelled defects move
the trim the way their physics says (a weight between M3 and M4 moves the centre of gravity to the left,
+roll lever; a cut M3 propeller, a counter-clockwise rotor, lowers the yaw moment of the commanded thrust).
"""
from pathlib import Path

import numpy as np
import pytest

from sim.config import CONFIG_DIR, load_sim_config, load_vehicle
from sim.diagnosis.canonical import apply_effects
from sim.diagnosis.trim import compare, hover_trim
from sim.flight import Flight
from sim.guidance.waypoints import Waypoint
from sim.recording import Recording

CF = CONFIG_DIR / "vehicle" / "crazyflie21.yaml"
REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "crazypad" / "motor_data"


def _hover(sim, seed):
    f = Flight(sim, waypoints=[Waypoint(0.0, 0.0, 0.5)], seed=seed)
    f.set_input("throttle", 0.6)
    return Recording.from_array(f.columns, f.run(25.0)).without_truth()


def test_a_weak_rotor_is_named_from_the_hover_commands():
    base = load_sim_config(vehicle=CF)
    v = base.vehicle
    good = [hover_trim(_hover(base, s), v, f"good {s}") for s in (1, 2, 3)]
    weak = apply_effects(base, {"motor_gain_mismatch": {"d1": 0.0, "d2": 0.0, "d3": -0.10, "d4": 0.0}})
    out = compare(hover_trim(_hover(weak, 4), v, "weak"), good, v)
    assert out["changed"]
    assert out["best"]["kind"] == "motor_gain" and out["best"]["rotor"] == 3
    assert out["best"]["delta"] == pytest.approx(-0.10, abs=0.02)
    # and a good flight is not a finding
    assert not compare(hover_trim(_hover(base, 5), v, "good 5"), good, v)["changed"]


def _trims(folder: str, unit: str, v):
    from sim.readers import read_recording
    return [hover_trim(read_recording(f, v), v, f.name) for f in sorted((REAL.parent / folder).glob(unit + "_log*"))]


@pytest.mark.skipif(not REAL.is_dir(), reason=f"real flights not found at {REAL}")
@pytest.mark.parametrize("folder,unit,n", [("motor_data", "E8", 7), ("motor_data", "E9", 5), ("controller_data", "E8", 5)])
def test_crazypad_good_flights_left_out_are_within_the_spread(folder, unit, n):
    v = load_vehicle(CF)
    normal = _trims(f"{folder}/normal_flight", unit, v)
    assert len(normal) == n
    for i, t in enumerate(normal):
        c = compare(t, normal[:i] + normal[i + 1:], v)
        assert not c["changed"], c["summary"]
    if folder == "motor_data":          # the voltage is logged: the weight is a channel, at the fitted exponent
        assert all(c is not None for c in compare(normal[0], normal[1:], v)["z"])


@pytest.mark.skipif(not REAL.is_dir(), reason=f"real flights not found at {REAL}")
def test_crazypad_added_weight_is_a_payload_toward_m3_m4():
    """E8 with a weight taped between M3 (back left) and M4 (front left), whose edge midpoint is y = +32.5 mm."""
    v = load_vehicle(CF)
    normal = _trims("motor_data/normal_flight", "E8", v)
    for t in _trims("motor_data/add_weight_W1_near_M3_M4", "E8", v):
        c = compare(t, normal, v)
        assert c["changed"] and c["best"]["kind"] == "payload", c["summary"]
        assert c["z"][3] > 3.0                                  # heavier, beyond the good flights' spread
        assert 1e-3 < c["best"]["mass_kg"] < 4e-3               # grams, on a 27 g vehicle
        x, y = c["best"]["at_m"]
        assert 0.010 < y < 0.045 and abs(x) < 0.015              # on the M3/M4 side, near the middle
    # the controller logs carry no voltage: only the roll lever, which moves the same way but stays below 3 std
    normal_c = _trims("controller_data/normal_flight", "E8", v)
    for t in _trims("controller_data/add_weight_W1_near_M3_M4", "E8", v):
        c = compare(t, normal_c, v)
        assert c["z"][3] is None and "battery" in c["weight_untestable"]
        assert c["z"][0] > 1.5


@pytest.mark.skipif(not REAL.is_dir(), reason=f"real flights not found at {REAL}")
@pytest.mark.parametrize("unit", ["E8", "E9"])
def test_crazypad_cut_m3_propeller_lowers_the_ccw_reaction_torque(unit):
    """M3 spins ccw: a shorter blade at the thrust hover needs drags less, so the yaw trim of the ccw pair drops.

    The yaw trim cannot tell M3 from M1 (same spin); the controller logs are the ones where the shift
    clears 3 std (E9's are controller logs only: motor_data/cut_propeller_M3_2mm/E9_log00-02 are
    byte-for-byte copies of controller_data/cut_propeller_M3_2mm/E8_log00-02).
    """
    v = load_vehicle(CF)
    normal = _trims("controller_data/normal_flight", unit, v)
    cut = _trims("controller_data/cut_propeller_M3_2mm", unit, v)
    assert len(cut) == 3
    results = [compare(t, normal, v) for t in cut]
    assert all(c["z"][2] < -2.0 for c in results)               # every flight: yaw of the commanded thrust lower
    named = [c for c in results if c["changed"]]
    assert len(named) >= 2
    for c in named:
        torque = {h["rotor"]: h for h in c["hypotheses"] if h["kind"] == "rotor_torque"}
        assert torque[3]["delta"] < 0 and torque[3]["misfit_z"] < 3.0      # M3 dragging less explains it
        assert torque[3]["delta"] + 2 * torque[3]["delta_std"] < 0
        assert any(h["kind"] == "rotor_torque" for h in [c["best"]] + c["indistinguishable"])


def test_a_trim_compares_like_with_like():
    base = load_sim_config(vehicle=CF)
    v = base.vehicle
    good = [hover_trim(_hover(base, s), v, f"good {s}") for s in (1, 2, 3)]
    other = dict(good[0], name="rebuilt", command_source="mixer request (motor.mK)")
    with pytest.raises(ValueError, match="like with like"):
        compare(other, good[1:], v)


@pytest.mark.skipif(not REAL.is_dir(), reason=f"real flights not found at {REAL}")
def test_crazypad_trims_move_as_the_labelled_defects_say():
    from sim.readers import read_recording
    v = load_vehicle(CF)

    def trims(folder):
        return [hover_trim(read_recording(f, v), v, f.name) for f in sorted((REAL / folder).glob("E8_log*"))]
    normal = trims("normal_flight")
    assert len(normal) == 7
    for i, n in enumerate(normal):          # leave one out: a good flight is within the others' spread
        assert not compare(n, normal[:i] + normal[i + 1:], v)["changed"]
    for t in trims("add_weight_W1_near_M3_M4"):
        c = compare(t, normal, v)
        assert c["z"][0] > 2.0                                   # roll lever: the centre of gravity moved left
        assert next(h for h in c["hypotheses"] if h["kind"] == "cg_offset")["dy_m"] > 0
    for t in trims("cut_propeller_M3_2mm"):
        assert compare(t, normal, v)["z"][2] < -1.0              # yaw moment of the commanded thrust lower
