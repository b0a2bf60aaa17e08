"""The log row declared once (sim.flight.LOG_ROW): its columns, the compiled writer that fills it, the telemetry
frame and the link's rotor fields all follow the vehicle file's rotors."""

import numpy as np
import pytest

from backend.link.layout import LinkConfig, check_vehicle, load_link_config
from backend.session import TELEMETRY_FIELDS, telemetry_fields
from sim.config import CONFIG_DIR, ConfigError, load_sim_config
from sim.flight import LOG_COLUMNS, LOG_ROW, Flight, log_columns, log_layout, rotor_labels, tick
from sim.guidance import waypoints as W
from sim.guidance.waypoints import Waypoint
from sim.layout import ROTORS, RotorLayout

VEHICLES = {"qball_x4": 4, "crazyflie21": 4, "hexarotor": 6}
SENTINEL = 1.2345e300          # no value the writer could produce


def _sim(name):
    return load_sim_config(vehicle=CONFIG_DIR / "vehicle" / f"{name}.yaml")


def test_a_rotor_layout_places_each_slot_for_any_rotor_count():
    lay = RotorLayout("r", [("a", "x"), ("m", ROTORS, "y"), ("b", 2, "z"), ("v", ROTORS, "w"), ("c", "k")])
    assert lay.for_rotors(3).names() == ["a", "m1", "m2", "m3", "b1", "b2", "v1", "v2", "v3", "c"]
    # index = fixed + per_rotor * n, the same as the concrete layout's offset
    for n in (1, 4, 8):
        concrete = lay.for_rotors(n)
        assert all(lay.index(k, n) == concrete[k] for k in concrete.slots) and lay.size(n) == concrete.size
    with pytest.raises(ValueError, match="declared twice"):
        RotorLayout("r", [("a", "x"), ("a", ROTORS, "y")])
    with pytest.raises(ValueError, match="9 rotors"):
        lay.for_rotors(9)


def test_the_qball_row_is_the_recordings_columns_in_their_order():
    """New Qball recordings keep the columns and order of every recording written before (recording.md)."""
    assert LOG_COLUMNS == tuple(log_columns(4)) and len(LOG_COLUMNS) == 63
    assert LOG_COLUMNS[:5] == ("t", "pwm1", "pwm2", "pwm3", "pwm4")
    assert LOG_COLUMNS[-7:] == ("true_v1", "true_v2", "true_v3", "true_v4", "true_battery_v", "true_fx_ext", "true_fy_ext")


@pytest.mark.parametrize("name", list(VEHICLES))
def test_the_compiled_writer_fills_every_slot_with_its_signal(name):
    n = VEHICLES[name]
    f = Flight(_sim(name), waypoints=[Waypoint(0.2, -0.1, 0.6)], seed=3)
    assert f.columns == log_layout(n).names() and f.columns.count(f"pwm{n}") == 1 and f"pwm{n + 1}" not in f.columns
    f.set_input("throttle", 1.0)
    f.run(3.0)
    row = np.full(f.nlog, SENTINEL)
    x0 = f.x.copy()
    t0, wp = f.t, f.fm[W.FM_WP]
    written = tick(*f.groups(), f.noise.take(1)[0], row, f.dt, f.method)
    assert written == LOG_ROW.size(n) == f.nlog
    assert not np.any(row == SENTINEL), [c for c, v in zip(f.columns, row) if v == SENTINEL]
    c = {k: i for i, k in enumerate(f.columns)}
    assert row[c["t"]] == t0
    assert [row[c[f"pwm{i + 1}"]] for i in range(n)] == list(f.u)                 # the commands applied
    assert [row[c[f"true_v{i + 1}"]] for i in range(n)] == list(x0[13:13 + n])   # the motor states before the step
    assert (row[c["true_x"]], row[c["true_y"]], row[c["true_z"]]) == tuple(x0[:3])
    assert row[c["fsm_state"]] == f.state and row[c["wp_index"]] == wp
    assert row[c["throttle_stick"]] == 1.0


def test_the_telemetry_frame_has_one_motor_per_rotor():
    assert [k for k in TELEMETRY_FIELDS if k.startswith("pwm")] == ["pwm1", "pwm2", "pwm3", "pwm4"]
    hexa = telemetry_fields(log_layout(6), simulated=True)
    assert [k for k in hexa if k.startswith("pwm")] == [f"pwm{i}" for i in range(1, 7)] and "true_z" in hexa
    assert "true_z" not in telemetry_fields(log_layout(6), simulated=False)


def test_rotor_labels_are_the_vehicle_files_names():
    assert [r["label"] for r in rotor_labels(_sim("crazyflie21").vehicle)][0].startswith("M1")
    assert [r["column"] for r in rotor_labels(_sim("hexarotor").vehicle)] == [f"pwm{i}" for i in range(1, 7)]
    v = _sim("qball_x4").vehicle
    unnamed = v.model_copy(update={"rotors": [r.model_copy(update={"name": ""}) for r in v.rotors]})
    assert [r["label"] for r in rotor_labels(unnamed)] == ["rotor 1", "rotor 2", "rotor 3", "rotor 4"]


def test_the_links_rotor_fields_follow_the_vehicles_log_row():
    d = load_link_config().model_dump()
    d["qball_to_host"]["message_bytes"] = None
    d["qball_to_host"]["fields"] += [{"name": "pwm5", "min": 0.0, "max": 1.0}, {"name": "pwm6", "min": 0.0, "max": 1.0}]
    six = LinkConfig.model_validate(d)
    check_vehicle(six, _sim("hexarotor"))                 # a hexarotor's link carries its six motors
    with pytest.raises(ConfigError, match="no rotor 5"):
        check_vehicle(six, _sim("qball_x4"))
    with pytest.raises(ConfigError, match=r"missing pwm5, pwm6: the station records the motor command of each "
                                          r"of the vehicle's 6 rotors"):
        check_vehicle(load_link_config(), _sim("hexarotor"))   # the Qball's four-motor link for six rotors
    d = load_link_config().model_dump()
    d["qball_to_host"]["message_bytes"] = None
    d["qball_to_host"]["fields"] = [f for f in d["qball_to_host"]["fields"] if f["name"] != "pwm3"]
    with pytest.raises(ConfigError, match="missing pwm3"):
        check_vehicle(LinkConfig.model_validate(d), _sim("qball_x4"))
