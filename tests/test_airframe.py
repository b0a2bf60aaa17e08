"""The airframe as data (sim/airframe.py): allocation and mixer from the rotor list; other vehicles fly.

Expected values are derived by hand from the vehicle files: the Qball-X4's
model.md (K = 120 N, K_yaw = 4 N m per unit duty, l = 0.2 m), the Crazyflie
2.1's published thrust curve (Förster 2015: F = 2.130295e-11 u^2 + 1.032633e-6 u
per rotor, u in PWM counts) and its 27 g mass.
"""
import math

import numpy as np
import pytest
import yaml

from sim import layout as L
from sim.config import CONFIG_DIR, ConfigError, load_sim_config, load_vehicle
from sim.dynamics import derivatives
from sim.flight import Flight
from sim.guidance.waypoints import ST_CONT_HOVER, Waypoint
from sim.vehicle import initial_state, vehicle_params

CF = CONFIG_DIR / "vehicle" / "crazyflie21.yaml"


def test_qball_mixer_is_the_thesis_mixer():
    af = load_vehicle(CONFIG_DIR / "vehicle" / "qball_x4.yaml").airframe
    # model.md eq. 34: u1 = u_th + u_theta - u_psi (rear), u2 = u_th - u_theta - u_psi (front),
    # u3 = u_th + u_phi + u_psi (left), u4 = u_th - u_phi + u_psi (right)
    assert af.mixer.tolist() == [[1, 0, 1, -1], [1, 0, -1, -1], [1, 1, 0, 1], [1, -1, 0, 1]]
    # per unit channel: sum F = 4 K, L = 2 K l, M = 2 K l, N = 4 K_yaw
    np.testing.assert_allclose(af.channel_gain, np.diag([480.0, 48.0, 48.0, 16.0]), atol=1e-12)
    assert af.hover_channel == 1.4 * 9.81 / 480     # m g / (4 K), exact for a linear thrust curve


def test_crazyflie_hover_command_from_its_thrust_curve():
    v = load_vehicle(CF)
    # F(u) = m g / 4 = 0.027 * 9.81 / 4 = 0.06622 N per rotor: a u^2 + b u - F = 0
    a, b, F = 2.130295e-11, 1.032633e-6, 0.027 * 9.81 / 4
    u = (-b + math.sqrt(b * b + 4 * a * F)) / (2 * a)
    assert u == pytest.approx(36556.2, abs=0.1)
    np.testing.assert_allclose(v.airframe.hover_state, u, rtol=1e-9)
    # Bitcraze numbering M1 front-right, M2 back-right, M3 back-left, M4 front-left; M1, M3 counter-clockwise
    assert [r.spin for r in v.rotors] == ["ccw", "cw", "ccw", "cw"]
    M = v.airframe.mixer
    assert M[:, 1].tolist() == [-1, -1, 1, 1]      # +roll (right side down): left rotors M3, M4 up
    assert M[:, 2].tolist() == [-1, 1, 1, -1]      # +pitch (nose down): back rotors M2, M3 up
    assert M[:, 3].tolist() == [-1, 1, -1, 1]      # +yaw (nose left): clockwise M2, M4 up


@pytest.mark.parametrize("vehicle", ["qball_x4.yaml", "crazyflie21.yaml"])
def test_channels_produce_their_own_moment_only(vehicle):
    """Each channel, through the mixer and the nonlinear dynamics, gives its own axis' moment with the right sign."""
    sim = load_sim_config(vehicle=CONFIG_DIR / "vehicle" / vehicle)
    p = vehicle_params(sim)
    af = sim.vehicle.airframe
    span = sim.vehicle.pwm_max - sim.vehicle.idle_command
    for ch in (1, 2, 3):
        du = np.zeros(4)
        du[ch] = 1e-3 * span
        v = af.hover_state + af.mixer @ du
        x = initial_state(p, position=(0, 0, 5.0), motors=v)
        xd = np.empty(L.NX)
        derivatives(x, np.full(af.n, sim.vehicle.idle_command) + v, np.zeros(3), p, xd)
        wdot = xd[L.P:L.R + 1]
        assert wdot[ch - 1] > 0
        others = [wdot[k] for k in range(3) if k != ch - 1]
        assert np.max(np.abs(others)) < 1e-9 * abs(wdot[ch - 1])


def test_rotor_moments_follow_hub_and_spin(cfg):
    """One rotor of thrust F at hub (x, y): moments (y F, -x F, -s tau) (hand-derived r x F, reaction torque)."""
    p = vehicle_params(cfg)
    x = initial_state(p, position=(0, 0, 5.0))
    x[L.V1 + 2] = 0.01          # rotor 3 (left, y = +0.2 m, clockwise): F = 1.2 N, tau = 0.04 N m
    xd = np.empty(L.NX)
    derivatives(x, np.full(4, 0.05), np.zeros(3), p, xd)
    assert xd[L.P] == pytest.approx(0.2 * 1.2 / 0.03, rel=1e-12)
    assert xd[L.Q] == pytest.approx(0.0, abs=1e-15)
    assert xd[L.R] == pytest.approx(+0.04 / 0.04, rel=1e-12)   # clockwise rotor pushes the nose left


def _hover(sim, seconds=20.0, height=0.5, seed=1):
    f = Flight(sim, waypoints=[Waypoint(0.0, 0.0, height)], seed=seed)
    f.set_input("throttle", 0.6)
    log = f.run(seconds)
    return f, log, {n: i for i, n in enumerate(f.columns)}


def test_crazyflie_hovers_on_its_thrust_curve():
    sim = load_sim_config(vehicle=CF)
    f, log, C = _hover(sim)
    late = log[:, C["t"]] > 15.0
    assert f.state == ST_CONT_HOVER
    assert np.max(np.abs(log[late, C["true_z"]] - 0.5)) < 0.02
    assert np.max(np.hypot(log[late, C["true_x"]], log[late, C["true_y"]])) < 0.02
    # the mean command is the hover command of the thrust curve (36,556 counts, above), within 1 %
    pwm = log[late][:, [C[f"pwm{i}"] for i in range(1, 5)]]
    assert np.mean(pwm) == pytest.approx(36556.2, rel=0.01)
    assert np.all(np.isnan(log[:, C["sonar"]]))          # the vehicle file lists no sonar


def test_crazyflie_flies_a_waypoint_mission(tmp_path):
    from sim.mission import load_waypoint_mission
    from sim.scenario import run_scenario

    m = run_scenario(load_waypoint_mission("scenario1"), tmp_path, sim=load_sim_config(vehicle=CF), figures=False)
    assert m["all_steps_settled"]
    assert m["max_cross_track_error_m"] < 0.1
    assert [s["axis"] for s in m["steps"]] == ["z", "x", "y"]      # the height step is measured (Optitrack z)
    assert m["steps"][0]["rise_time_s"] is not None


HEX = """
name: hexarotor
mass_kg: 1.4
jxx_kgm2: 0.03
jyy_kgm2: 0.03
jzz_kgm2: 0.05
gravity_m_s2: 9.81
pwm_min: 0.05
pwm_max: 0.10
rotor_plane_height_m: 0.1
radius_m: 0.35
max_tilt_deg: 5.0
sensors: [imu, magnetometer, sonar, mocap, battery]
battery_file: {cfg}/vehicle/battery.yaml
sensors_file: {cfg}/sensors/qball_x4.yaml
gains_file: {cfg}/gains/default.yaml
rotors:
"""


def _hex_file(tmp_path):
    """Six rotors at 60 deg, alternating spins, 80 N per unit duty each."""
    rotors = []
    for k in range(6):
        a = math.radians(30 + 60 * k)
        rotors.append({"name": f"R{k + 1}", "position_m": [round(0.25 * math.cos(a), 6), round(0.25 * math.sin(a), 6), 0.0],
                       "spin": "ccw" if k % 2 == 0 else "cw", "thrust_n": [0.0, 80.0], "torque_nm": [0.0, 2.7],
                       "bandwidth_rad_s": 15.0})
    path = tmp_path / "hex.yaml"
    path.write_text(HEX.format(cfg=CONFIG_DIR) + yaml.safe_dump(rotors))
    return path


def test_a_hexarotor_file_flies_a_hover(tmp_path):
    """No code knows about six rotors: the file is enough."""
    sim = load_sim_config(vehicle=_hex_file(tmp_path))
    assert sim.vehicle.n_rotors == 6
    f, log, C = _hover(sim)
    assert f.columns.count("pwm6") == 1 and "pwm7" not in f.columns
    late = log[:, C["t"]] > 15.0
    assert np.max(np.abs(log[late, C["true_z"]] - 0.5)) < 0.04
    assert np.max(np.hypot(log[late, C["true_x"]], log[late, C["true_y"]])) < 0.05
    # hover: six rotors share the weight, u - idle = m g / (6 * 80)
    pwm = log[late][:, [C[f"pwm{i}"] for i in range(1, 7)]]
    assert np.mean(pwm) == pytest.approx(0.05 + 1.4 * 9.81 / 480, rel=0.01)


def test_a_hexarotor_mission_is_recorded_with_its_six_motor_columns(tmp_path):
    """`qball sim`'s path (sim/scenario.py fly_mission): the recording has the vehicle's own columns."""
    from sim.mission import load_waypoint_mission
    from sim.readers import read_recording
    from sim.scenario import fly_mission
    sim = load_sim_config(vehicle=_hex_file(tmp_path))
    res = fly_mission(load_waypoint_mission("hover"), sim, seed=1, duration_s=12.0, out_csv=tmp_path / "hex.csv")
    rec = read_recording(tmp_path / "hex.csv")
    assert [n for n in rec.names if n.startswith("pwm")] == [f"pwm{i}" for i in range(1, 7)]
    assert len(rec) == len(res.recording) == 12.0 / sim.settings.dt_s
    assert np.nanmax(rec["true_z"]) > 0.3                           # it took off on six rotors


def test_rotors_on_one_line_are_refused(tmp_path):
    data = yaml.safe_load((CONFIG_DIR / "vehicle" / "qball_x4.yaml").read_text())
    for r in data["rotors"]:
        r["position_m"] = [r["position_m"][0], 0.0, 0.0]      # no roll authority
    path = tmp_path / "line.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"line.yaml: field 'rotors'.*rank < 4"):
        load_vehicle(path)


def test_a_vehicle_too_weak_to_hover_is_refused(tmp_path):
    data = yaml.safe_load((CONFIG_DIR / "vehicle" / "qball_x4.yaml").read_text())
    data["mass_kg"] = 3.0       # 4 x 120 N x 0.05 = 24 N < 29.4 N
    path = tmp_path / "heavy.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"heavy.yaml: field 'rotors': at full command they give 24 N"):
        load_vehicle(path)


def test_a_firmware_mixer_must_have_a_row_per_rotor(tmp_path):
    data = yaml.safe_load((CONFIG_DIR / "vehicle" / "crazyflie21.yaml").read_text())
    data["log_mixer"]["rotors"] = data["log_mixer"]["rotors"][:3]
    path = tmp_path / "three.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"three.yaml: field 'log_mixer.rotors': 3 rows for 4 rotors"):
        load_vehicle(path)
    data["log_mixer"]["rotors"] = [row[:3] for row in yaml.safe_load(
        (CONFIG_DIR / "vehicle" / "crazyflie21.yaml").read_text())["log_mixer"]["rotors"]]
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"field 'log_mixer.rotors.0': 3 coefficients for 4 inputs"):
        load_vehicle(path)


@pytest.mark.slow
def test_a_hexarotor_flies_an_idvd_plan_judged_on_its_own_columns(tmp_path):
    """The IDVD flight (sim/planning/fly.py) reads each vehicle's own log row: on six rotors every column after
    the rotor block sits two pwm and two true_v places later than on the Qball, so the Qball's columns would
    record a wrong header and judge the flight on other signals."""
    from sim.planning.fly import run_idvd_scenario
    from sim.planning.problem import load_mission
    from sim.readers import read_recording
    sim = load_sim_config(vehicle=CONFIG_DIR / "vehicle" / "hexarotor.yaml")
    assert sim.vehicle.n_rotors == 6
    m = run_idvd_scenario("idvd_obstacle", tmp_path, sim=sim, seed=3, figures=False)
    rec = read_recording(tmp_path / "recording.csv")
    assert [n for n in rec.names if n.startswith("pwm")] == [f"pwm{i}" for i in range(1, 7)]
    mission = load_mission("idvd_obstacle")
    v = m["vehicles"][mission.vehicles[0].name]
    goal = np.array(mission.vehicles[0].goal.position_m)
    last = np.array([rec["true_x"][-1], rec["true_y"][-1], rec["true_z"][-1]])
    # the metric is the recorded truth's distance from the goal (1 mm: the CSV's printed digits)
    assert v["final_position_error_m"] == pytest.approx(float(np.linalg.norm(last - goal)), abs=1e-3)
    assert v["final_position_error_m"] < 0.05 and m["tracking_rms_m"] < 0.05     # it flew the plan
    assert m["min_clearance_m"] >= 0.0
