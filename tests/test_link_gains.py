"""Gains over the link and a vehicle without its own tracker, without sockets: the layout rules (`gain:` fields,
`gains_version`, `extends`), the emulated vehicle applying and reporting a change, and flying on the pose the
station sends up (not its own tracker)."""
import math

import pytest
import yaml

from backend.emulator.onboard import EmulatedQball
from backend.link.layout import LINK_DIR, load_link_config
from sim.config import ConfigError
from sim.flight import LOG_COLUMNS
from sim.guidance import waypoints as W

from conftest import command

COL = {n: i for i, n in enumerate(LOG_COLUMNS)}


@pytest.fixture(scope="module")
def gains_link():
    return load_link_config(LINK_DIR / "thesis_gains.yaml")


def test_the_gains_layout_extends_the_thesis_layout(gains_link):
    base = load_link_config()
    assert gains_link.host_to_qball.names[:len(base.host_to_qball.names)] == base.host_to_qball.names
    assert gains_link.qball_to_host.names == base.qball_to_host.names + ["gains_version"]
    assert gains_link.gain_fields["gain_position_kp"] == "position.kp" and not base.gain_fields
    assert gains_link.timing == base.timing


def _write(tmp_path, data, name="v.yaml"):
    f = tmp_path / name
    f.write_text(yaml.safe_dump(data))
    return f


@pytest.mark.parametrize("change, message", [
    ({"host_to_qball": {"append": [{"name": "gain_x", "gain": "position.kq"}]}}, "not a numeric gain"),
    ({"host_to_qball": {"append": [{"name": "gain_x", "gain": "position.kp"}]}},
     "'gains_version' is needed both ways"),
    ({"host_to_qball": {"append": [{"name": "gains_version"}, {"name": "gain_x", "gain": "position.kp"}],
                        "message_bytes": 200}, "qball_to_host": {"append": [{"name": "gains_version"}]}},
     "message_bytes is 200 but 27 float64 fields"),
])
def test_a_bad_gains_layout_fails_at_load_naming_the_rule(tmp_path, change, message):
    data = {"extends": str(LINK_DIR / "default.yaml"), "name": "x"}
    for k, v in change.items():
        data[k] = {"message_bytes": None, **v} if "message_bytes" not in v else v
    with pytest.raises(ConfigError, match=message):
        load_link_config(_write(tmp_path, data))


def test_extends_in_a_cycle_is_an_error(tmp_path):
    _write(tmp_path, {"extends": "b.yaml", "name": "a"}, "a.yaml")
    b = _write(tmp_path, {"extends": "a.yaml", "name": "b"}, "b.yaml")
    with pytest.raises(ConfigError, match="cycle"):
        load_link_config(b)


def test_the_vehicle_applies_a_new_gains_version_and_reports_it(gains_link):
    q = EmulatedQball(gains_link, seed=1)
    c, t = q.commands, q.telemetry_codec
    assert q.telemetry(q.step())[t.index["gains_version"]] == 0          # its own gains
    carried = {n: 0.0 for n in gains_link.gain_fields}
    g = q.flight.gains_cfg
    base = dict(gain_position_kp=0.9, gain_position_ki=g.position.ki, gain_position_kd=g.position.kd,
                gain_vlimit=g.limits.vlimit, gain_tlimit=g.limits.tlimit, gain_height_kp=g.height.kp,
                gain_height_ki=g.height.ki, gain_height_kd=g.height.kd, gain_heading_kp=g.heading.kp,
                gain_heading_kd=g.heading.kd)
    assert set(base) == set(carried)
    q.apply(command(c, gains_version=3, **base))
    assert q.flight.gains_cfg.position.kp == 0.9 and q.telemetry(q.step())[t.index["gains_version"]] == 3
    # a value the gains config refuses (kd must be > 0) is not applied: version 3 stays reported
    q.apply(command(c, gains_version=4, **{**base, "gain_position_kd": 0.0}))
    assert q.flight.gains_cfg.position.kd == g.position.kd and q.gains_refused == 1
    assert q.telemetry(q.step())[t.index["gains_version"]] == 3
    # the gains stay in force when the station arms a new flight (the onboard model restarts)
    q.flight.fm[W.FM_STATE] = W.ST_LANDED
    q.apply(command(c, fsm_state=W.ST_INIT, gains_version=3, **base))
    assert q.flights == 2 and q.flight.gains_cfg.position.kp == 0.9


def test_without_its_own_tracker_the_vehicle_flies_on_the_pose_sent_up(gains_link):
    q = EmulatedQball(gains_link, seed=1, start_position=(0.4, -0.3, 0.0), external_mocap=True)
    row = q.step()
    assert math.isnan(row[COL["mocap_x"]]) and row[COL["flag_mocap_lost"]] == 1.0   # nothing sent yet
    c = q.commands
    q.apply(command(c, mocap_x=1.25, mocap_y=-0.5, mocap_z=0.1, mocap_yaw=0.2, mocap_valid=1.0))
    row = q.step()
    assert row[COL["mocap_x"]] == 1.25 and row[COL["mocap_yaw"]] == 0.2 and row[COL["flag_mocap_lost"]] == 0.0
    assert row[COL["true_x"]] == pytest.approx(0.4)           # where it really is: the tracker lies, it believes it
    # no new command: the pose is held for pose_hold_s, then it is not tracked (the onboard timeout counts)
    hold = round(gains_link.timing.pose_hold_s / q.flight.dt)
    for _ in range(hold):
        q.no_command()
        assert q.step()[COL["mocap_x"]] == 1.25
    q.no_command()
    assert q.step()[COL["flag_mocap_lost"]] == 1.0
    q.apply(command(c, mocap_x=1.25, mocap_y=-0.5, mocap_z=0.1, mocap_yaw=0.2, mocap_valid=1.0))
    assert q.step()[COL["flag_mocap_lost"]] == 0.0
    q.set_link_ok(False)                                      # the pose came over the link: gone with it
    assert q.step()[COL["flag_mocap_lost"]] == 1.0
