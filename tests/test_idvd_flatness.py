"""Flatness map consistency on planned references: thrust, attitude, and the derivatives of the samples."""
import math

import numpy as np
import pytest

from sim.config import load_sim_config, validate
from sim.planning import build_problem, load_mission, plan
from sim.planning.flatness import attitude_thrust, thrust_direction
from sim.planning.problem import IdvdMission


@pytest.fixture(scope="module")
def vehicle():
    return load_sim_config().vehicle


@pytest.fixture(scope="module")
def thesis_plan(vehicle):
    return plan(build_problem(load_mission("idvd_obstacle"), vehicle))


@pytest.fixture(scope="module")
def fast_plan(vehicle):
    """A quicker, headed manoeuvre so that attitude, thrust and jerk are not tiny."""
    d = load_mission("idvd_obstacle").model_dump(mode="json")
    d["desired_time_s"] = 8.0
    d["vehicles"][0]["heading_deg"] = 30.0
    d["vehicles"][0]["goal"]["position_m"] = [1.5, 0.3, 1.4]
    return plan(build_problem(validate(IdvdMission, d), vehicle))


@pytest.mark.parametrize("name", ["thesis_plan", "fast_plan"])
def test_thrust_vector_over_mass_minus_gravity_is_the_acceleration(name, request, vehicle):
    ref = request.getfixturevalue(name).reference
    b3 = thrust_direction(ref.attitude[:, 0], ref.attitude[:, 1], ref.attitude[:, 2])
    specific = ref.thrust[:, None] * b3 / vehicle.mass_kg - np.array([0.0, 0.0, vehicle.gravity_m_s2])
    assert np.max(np.abs(specific - ref.acceleration)) < 1e-9


def test_attitude_matches_the_thesis_formulas_at_zero_heading(thesis_plan, vehicle):
    ref = thesis_plan.reference
    a = ref.acceleration
    g = vehicle.gravity_m_s2
    theta = np.arctan(a[:, 0] / (a[:, 2] + g))  # eq. 50
    phi = np.arcsin(-a[:, 1] / np.sqrt(a[:, 0] ** 2 + a[:, 1] ** 2 + (a[:, 2] + g) ** 2))
    assert np.max(np.abs(ref.attitude[:, 1] - theta)) < 1e-12
    assert np.max(np.abs(ref.attitude[:, 0] - phi)) < 1e-12
    assert np.allclose(ref.thrust, vehicle.mass_kg * np.linalg.norm(a + [0, 0, g], axis=1))


def test_sign_conventions_positive_pitch_accelerates_north_positive_roll_west_negative():
    g, m = 9.81, 1.4
    phi, theta, _ = attitude_thrust(np.array([[0.5, 0.0, 0.0], [0.0, 0.5, 0.0]]), 0.0, g, m)
    assert theta[0] > 0 and abs(phi[0]) < 1e-15  # +x (North) acceleration: nose down
    assert phi[1] < 0 and abs(theta[1]) < 1e-15  # +y (West) acceleration: left side down (negative roll)
    # with heading 90 deg (nose West) a West acceleration is a pitch
    phi, theta, _ = attitude_thrust(np.array([0.0, 0.5, 0.0]), math.pi / 2, g, m)
    assert theta > 0 and abs(phi) < 1e-12


@pytest.mark.parametrize("name", ["thesis_plan", "fast_plan"])
def test_numerical_derivatives_of_the_samples_match_the_sampled_derivatives(name, request):
    ref = request.getfixturevalue(name).reference
    uniform = ref.t[:-1] if ref.t[-1] - ref.t[-2] < ref.t[1] - ref.t[0] - 1e-9 else ref.t  # drop a short last step
    n = uniform.size
    dt = ref.t[1] - ref.t[0]
    for value, deriv in ((ref.position, ref.velocity), (ref.velocity, ref.acceleration), (ref.acceleration, ref.jerk)):
        num = np.gradient(value[:n], dt, axis=0, edge_order=2)
        scale = max(np.max(np.abs(deriv[:n])), 1e-6)
        assert np.max(np.abs(num[1:-1] - deriv[1:n - 1])) < 1e-4 * scale + 1e-9


def test_reference_is_uniform_200hz_from_start_to_goal(thesis_plan):
    ref = thesis_plan.reference
    pb = thesis_plan.problem
    dt = np.diff(ref.t)
    assert np.allclose(dt[:-1], 1.0 / 200.0)
    assert dt[-1] <= 1.0 / 200.0 + 1e-12
    assert np.allclose(ref.state(0)[:3], pb.start[:3], atol=1e-9)  # position, velocity, acceleration (jerk is free)
    assert np.allclose(ref.position[-1], pb.goal[0], atol=1e-9)
    assert np.allclose(ref.velocity[-1], 0.0, atol=1e-9)
    assert np.allclose(ref.acceleration[-1], 0.0, atol=1e-9)
