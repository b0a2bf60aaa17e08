"""The C reference of the RK4 plant step (bench/rk4_ref.c) is the same maths as sim/dynamics.py.

bench/bench_sim.py times the numba step against that reference; the ratio means something only if the
two compute the same thing.  Here they are compared state by state (no timing is asserted).  Skipped
where no C compiler exists.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

from sim import layout as L
from sim.config import load_sim_config
from sim.dynamics import derivatives, step_ws
from sim.vehicle import vehicle_params

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))
import rk4_ref  # noqa: E402

DT = 0.005
STEPS = 200          # 1 s of flight from each state


@pytest.fixture(scope="module")
def ref():
    r = rk4_ref.build()
    if r is None:
        pytest.skip(rk4_ref.build.reason)
    return r


@pytest.fixture(scope="module")
def all_cases(cfg):
    return {c[0]: c[1:] for c in rk4_ref.cases(vehicle_params(cfg))}


def _names():
    return [c[0] for c in rk4_ref.cases(vehicle_params(load_sim_config()))]


@pytest.mark.parametrize("name", _names())
def test_c_derivatives_equal_numba(ref, all_cases, name):
    x, u, f, p = all_cases[name]
    xd = np.zeros(L.NX)
    derivatives(x, u, f, p, xd)
    np.testing.assert_allclose(ref.derivatives(x, u, f, p), xd, rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize("name", _names())
def test_c_rk4_steps_equal_numba_over_one_second(ref, all_cases, name):
    x, u, f, p = all_cases[name]
    assert rk4_ref.max_relative_difference(ref, x, u, f, p, DT, STEPS) <= 1e-12


def test_the_cases_exercise_every_branch(all_cases):
    # the comparison covers both kinematics, the aero terms, the drag moment, battery sag and the floor
    ps = [c[3] for c in all_cases.values()]
    assert {p[L.KINEMATICS] for p in ps} == {L.KIN_QUATERNION, L.KIN_THESIS}
    aero = [p for p in ps if p[L.HUB_DRAG] != 0.0]
    assert aero and all(p[L.DRAG_H] != 0 and p[L.BAT_EXP] != 0 and p[L.GE_RADIUS] > 0 for p in aero)
    assert any(c[0][L.Z] < 0.01 and c[0][L.VZ] < 0 for c in all_cases.values())


def test_a_different_vehicle_is_told_apart(ref, all_cases):
    # the comparison is sensitive: the reference on a vehicle 1 % heavier leaves the numba step at once
    x, u, f, p = all_cases["every aero term on, wind, quaternion"]
    heavy = p.copy()
    heavy[L.MASS] *= 1.01
    xc, xn = x.copy(), x.copy()
    ref.step(xc, u, f, heavy, DT)
    step_ws(xn, u, f, p, DT, L.RK4, np.empty((5, L.NX)))
    assert np.max(np.abs(xc - xn) / np.maximum(np.abs(xn), 1.0)) > 1e-6


def test_without_a_compiler_the_reference_says_why(monkeypatch):
    monkeypatch.setattr(rk4_ref.shutil, "which", lambda name: None)
    assert rk4_ref.build() is None
    assert "no C compiler" in rk4_ref.build.reason
