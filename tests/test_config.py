"""Configs load into typed models; bad values fail at load time naming file, field and reason."""
import shutil
from pathlib import Path

import pytest
import yaml

from sim.config import CONFIG_DIR, ConfigError, load_sim_config


def copy_configs(tmp_path: Path) -> Path:
    dst = tmp_path / "configs"
    shutil.copytree(CONFIG_DIR, dst)
    return dst


def edit(path: Path, fn):
    data = yaml.safe_load(path.read_text())
    fn(data)
    path.write_text(yaml.safe_dump(data))


def test_default_config_is_table_4(cfg):
    v = cfg.vehicle
    assert (v.mass_kg, v.jxx_kgm2, v.jyy_kgm2, v.jzz_kgm2) == (1.4, 0.03, 0.03, 0.04)
    # model.md "Rotors": 1 rear, 2 front, 3 left, 4 right at l = 0.2 m; 1, 2 counter-clockwise, 3, 4 clockwise
    assert [r.position_m for r in v.rotors] == [[-0.2, 0, 0], [0.2, 0, 0], [0, 0.2, 0], [0, -0.2, 0]]
    assert [r.spin for r in v.rotors] == ["ccw", "ccw", "cw", "cw"]
    assert all((r.thrust_n, r.bandwidth_rad_s, r.torque_nm) == ([0, 120], 15, [0, 4]) for r in v.rotors)
    assert (v.pwm_min, v.pwm_max) == (0.05, 0.10)


@pytest.mark.parametrize("field, value, reason", [
    ("mass_kg", -1.4, "greater than 0"),
    ("mass_kg", float("nan"), "finite"),
    ("pwm_max", 0.04, "pwm_max (0.04) must be greater than pwm_min"),
])
def test_bad_vehicle_values(tmp_path, field, value, reason):
    c = copy_configs(tmp_path)
    veh = c / "vehicle" / "qball_x4.yaml"
    edit(veh, lambda d: d.__setitem__(field, value))
    with pytest.raises(ConfigError) as e:
        load_sim_config(c / "sim" / "default.yaml")
    msg = str(e.value)
    assert str(veh.resolve()) in msg and field in msg and reason in msg


def test_missing_field(tmp_path):
    c = copy_configs(tmp_path)
    veh = c / "vehicle" / "qball_x4.yaml"
    edit(veh, lambda d: d.pop("jzz_kgm2"))
    with pytest.raises(ConfigError, match=r"qball_x4.yaml: field 'jzz_kgm2': Field required"):
        load_sim_config(c / "sim" / "default.yaml")


def test_bad_motor_field(tmp_path):
    c = copy_configs(tmp_path)
    veh = c / "vehicle" / "qball_x4.yaml"
    edit(veh, lambda d: d["rotors"][2].__setitem__("bandwidth_rad_s", 0))
    with pytest.raises(ConfigError, match=r"field 'rotors.2.bandwidth_rad_s'"):
        load_sim_config(c / "sim" / "default.yaml")


def test_unknown_field_rejected(tmp_path):
    c = copy_configs(tmp_path)
    edit(c / "sensors" / "qball_x4.yaml", lambda d: d["sonar"].__setitem__("colour", "red"))
    with pytest.raises(ConfigError, match=r"sonar.colour"):
        load_sim_config(c / "sim" / "default.yaml")


def test_not_yaml(tmp_path):
    f = tmp_path / "x.yaml"
    f.write_text("a: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_sim_config(f)
