"""Link configs: the default (thesis) layout loads and agrees with the vehicle; mistakes fail at load."""
import math

import numpy as np
import pytest
import yaml

from backend.link.layout import DEFAULT_LINK, Codec, LinkConfig, check_vehicle, load_link_config
from sim.config import ConfigError, load_sim_config
from sim.flight import LOG_COLUMNS


@pytest.fixture(scope="module")
def default():
    return load_link_config()


def _write(tmp_path, data):
    p = tmp_path / "link.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def _raw():
    return yaml.safe_load(DEFAULT_LINK.read_text())


def test_default_is_the_thesis_setup(default, cfg):
    assert default.host_uri == "tcpip://localhost:18005" and default.byte_order == "little"
    tx = default.host_to_qball.names
    assert tx[:16] == ["throttle_stick", "roll_stick", "pitch_stick", "yaw_stick", "mocap_x", "mocap_y", "mocap_z",
                       "mocap_roll", "mocap_pitch", "mocap_yaw", "mocap_valid", "cmd_x", "cmd_y", "cmd_z", "cmd_yaw",
                       "cmd_vx"]
    assert {"mode", "land", "abort", "fsm_state"} <= set(tx)
    rx = default.qball_to_host.names
    # telemetry uses recording column names (plus the emulator's flag)
    assert set(rx) - set(LOG_COLUMNS) == {"emulated"}
    assert default.host_to_qball.message_bytes == 8 * len(tx) and default.qball_to_host.message_bytes == 8 * len(rx)
    assert default.timing.watchdog_s == 0.2
    check_vehicle(default, cfg)


def test_message_size_must_match_field_count(tmp_path):
    d = _raw()
    d["qball_to_host"]["message_bytes"] += 8
    with pytest.raises(ConfigError) as e:
        load_link_config(_write(tmp_path, d))
    msg = str(e.value)
    assert "layout mismatch" in msg and "qball_to_host" in msg and "link.yaml" in msg


@pytest.mark.parametrize("mutate, words", [
    (lambda d: d["host_to_qball"]["fields"].append({"name": "cmd_x"}), "appears twice"),
    (lambda d: d["qball_to_host"]["fields"][1].update(min=0.5, max=0.1), "must be below max"),
    (lambda d: d["host_to_qball"]["fields"].pop(0), "throttle_stick"),
    (lambda d: d.update(byte_order="middle"), "byte_order"),
    (lambda d: d["qball_to_host"]["fields"][0].update(name="bad name"), "identifier"),
    (lambda d: d["timing"].update(watchdog_s=0), "watchdog_s"),
])
def test_bad_configs_fail_at_load(tmp_path, mutate, words):
    d = _raw()
    d["host_to_qball"].pop("message_bytes")
    d["qball_to_host"].pop("message_bytes")
    mutate(d)
    with pytest.raises(ConfigError) as e:
        load_link_config(_write(tmp_path, d))
    assert words in str(e.value)


def _with_rx_field(default, **field):
    rx = default.qball_to_host.model_dump()
    rx["message_bytes"] = None
    rx["fields"].append(field)
    return LinkConfig.model_validate({**default.model_dump(), "qball_to_host": rx})


@pytest.mark.parametrize("field, words", [
    ({"name": "pwm5", "min": 0, "max": 1}, "no rotor 5"),
    ({"name": "gyro_w"}, "no such sensor signal"),
])
def test_fields_must_name_the_vehicles_rotors_and_sensors(default, cfg, field, words):
    with pytest.raises(ConfigError) as e:
        check_vehicle(_with_rx_field(default, **field), cfg, "link.yaml")
    assert words in str(e.value) and "link.yaml" in str(e.value)


def test_limits_must_admit_the_vehicles_range(default, cfg):
    d = default.model_dump()
    for f in d["qball_to_host"]["fields"]:
        if f["name"] == "gyro_x":
            f["min"], f["max"] = -1.0, 1.0          # the gyro reads up to +-1.309 rad/s
        if f["name"] == "pwm1":
            f["max"] = 0.09                          # full throttle is 0.10
    with pytest.raises(ConfigError) as e:
        check_vehicle(LinkConfig.model_validate(d), cfg)
    assert "gyro's range" in str(e.value) and "PWM range" in str(e.value)


def test_telemetry_rate_must_be_the_control_rate(default):
    sim = load_sim_config()
    slow = sim.model_copy(update={"settings": sim.settings.model_copy(update={"dt_s": 0.01})})
    with pytest.raises(ConfigError, match="100 Hz"):
        check_vehicle(default, slow)


@pytest.mark.parametrize("order, fmt", [("little", "<f8"), ("big", ">f8")])
def test_codec_byte_order_and_plausibility(default, order, fmt):
    c = Codec(default.qball_to_host, order)
    v = np.arange(c.n, dtype=float) * 0.01
    data = c.encode(v)
    assert len(data) == c.size and data == v.astype(fmt).tobytes()
    assert np.array_equal(c.decode(data), v)
    ok = np.array([0.05 if n.startswith("pwm") else 0.0 for n in c.names])
    assert c.first_bad(ok) == -1
    bad = ok.copy()
    bad[c.index["sonar"]] = 1e9
    assert c.names[c.first_bad(bad)] == "sonar"
    nan = ok.copy()
    nan[c.index["mocap_x"]] = math.nan        # Optitrack lost: a legal "missing"
    assert c.first_bad(nan) == -1
    nan[c.index["pwm2"]] = math.nan
    assert c.names[c.first_bad(nan)] == "pwm2" and "NaN, not allowed" in c.describe_bad(nan, c.index["pwm2"])
