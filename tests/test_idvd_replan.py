"""Re-planning in flight: the splice is continuous up to the jerk, the goal and the limits are kept."""
import numpy as np
import pytest

from sim.config import load_sim_config
from sim.planning import build_problem, load_mission, needs_replan, plan, plan_mission, replan, splice
from sim.planning.idvd import trajectory_of
from sim.planning.replan import as_state, continuation

T_NOW_S = 10.0


@pytest.fixture(scope="module")
def original():
    return plan(build_problem(load_mission("idvd_obstacle"), load_sim_config().vehicle))


def test_replan_from_the_planned_state_splices_continuously_up_to_jerk(original):
    state = original.state_at(T_NOW_S)
    new = replan(original, T_NOW_S, state)
    assert new.feasible, new.report["infeasible_reason"]
    assert np.allclose(new.reference.state(0), state, atol=1e-9)  # position, velocity, acceleration, jerk
    assert new.t_offset_s == pytest.approx(T_NOW_S)
    flown = splice(original, new)
    k = int(np.searchsorted(flown.t, T_NOW_S))
    assert flown.t[k] == pytest.approx(T_NOW_S)
    dt = flown.t[k] - flown.t[k - 1]
    # one-sided: the old sample just before the splice, extrapolated by its derivatives, lands on the new state
    prev = flown.state(k - 1)
    for order in range(3):
        predicted = prev[order] + prev[order + 1] * dt
        assert np.allclose(predicted, flown.state(k)[order], atol=1e-5)
    jumps = np.abs(np.diff(flown.jerk, axis=0)).max(axis=0)
    assert np.all(jumps < 1e-3)  # no jerk step anywhere, in particular not at the splice
    # same goal, same absolute arrival time
    assert np.allclose(new.reference.position[-1], original.problem.goal[0], atol=1e-9)
    assert T_NOW_S + new.reference.t[-1] == pytest.approx(original.problem.desired_time_s, abs=0.5)


def test_replan_from_a_disturbed_state_starts_exactly_there(original):
    state = original.state_at(T_NOW_S).copy()
    state[0] += [0.05, -0.08, 0.03]  # pushed by a gust
    state[1] += [0.02, 0.01, 0.0]
    state[2] += [0.0, 0.02, 0.0]
    state[3] += [0.001, 0.0, 0.0]
    new = replan(original, T_NOW_S, {"position": state[0], "velocity": state[1], "acceleration": state[2],
                                     "jerk": state[3]})
    assert np.allclose(new.reference.state(0), state, atol=1e-9)
    assert new.feasible, new.report["infeasible_reason"]
    assert new.report["min_clearance_m"] >= 0.0
    assert new.report["parameters"]["jerk_start_tau"] is None  # the start jerk is imposed, not varied


def test_replan_keeps_other_vehicles_as_moving_obstacles():
    res = plan_mission(load_mission("idvd_exchange"), load_sim_config().vehicle)
    b = res.plans[1]
    new = replan(b, 8.0, b.state_at(8.0))
    assert new.feasible, new.report["infeasible_reason"]
    a_ref = res.plans[0].reference
    t_abs = new.reference.t + 8.0
    a_pos = np.stack([np.interp(t_abs, a_ref.t, a_ref.position[:, i]) for i in range(3)], axis=-1)
    assert np.min(np.linalg.norm(new.reference.position - a_pos, axis=1)) >= res.mission.min_separation_m - 1e-6


def test_needs_replan_threshold():
    ref = np.zeros((4, 3))
    assert not needs_replan(ref, [0.05, 0.0, 0.0], threshold_m=0.1)
    assert needs_replan(ref, [0.08, 0.08, 0.0], threshold_m=0.1)
    assert needs_replan({"position": [1.0, 0.0, 1.0]}, {"position": [1.0, 0.0, 1.2]}, 0.15)


def test_as_state_rejects_bad_shapes():
    assert as_state([1.0, 2.0, 3.0]).shape == (4, 3)
    with pytest.raises(ValueError):
        as_state([1.0, 2.0])


def test_the_first_guess_of_a_replan_is_the_old_plan_itself(original):
    """Rewritten in the new plan's parameters (speed factor continued, snap and goal jerk copied), the
    old plan's remainder is exactly representable: from the planned state re-planning starts on it."""
    state = original.state_at(T_NOW_S)
    remaining = original.problem.desired_time_s - T_NOW_S
    lam0, dlam0, z = continuation(original, T_NOW_S, state[0], remaining)
    pb = original.problem.with_start(state, remaining, lam0, dlam0)
    seed = trajectory_of(pb, z)
    t = np.linspace(0.0, seed.duration_s, 60)
    assert np.max(np.abs(seed.sample_at(t).position - original.trajectory.sample_at(t + T_NOW_S).position)) < 1e-8
    assert seed.duration_s == pytest.approx(original.reference.t[-1] - T_NOW_S, abs=1e-6)
