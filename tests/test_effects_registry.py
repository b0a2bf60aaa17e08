"""The effect registry (sim/effects/): every entry complete, and the simulator and the diagnosis agree on each.

The agreement test is the point of the registry: an effect switched on through
its config patch (what the generator hides in a flight) gives the simulator's
true parameters exactly the model quantities the diagnosis computes from the
same parameter values.
"""
from pathlib import Path

import numpy as np
import pytest

import sim.effects as effects_pkg
from sim.config import CONFIG_DIR, EnvironmentConfig, apply_overrides, load_sim_config
from sim.diagnosis.effects import Vocabulary
from sim.diagnosis.generate import case_names
from sim.diagnosis.pipeline import vehicle_context
from sim.effects import REGISTRY, Quantities
from sim.vehicle import true_quantities

VEHICLES = {"qball": None, "crazyflie": CONFIG_DIR / "vehicle" / "crazyflie21.yaml"}


@pytest.fixture(scope="module", params=list(VEHICLES))
def vcfg(request):
    return load_sim_config(vehicle=VEHICLES[request.param])


def _same(a: Quantities, b: Quantities) -> bool:
    return all(np.allclose(getattr(a, k), getattr(b, k), rtol=1e-12, atol=0) for k in Quantities.__slots__)


def test_one_module_per_effect():
    files = {p.stem for p in Path(effects_pkg.__file__).parent.glob("*.py")} - {"__init__", "base", "text", "discovered"}
    assert set(REGISTRY) == files
    assert len({e.order for e in REGISTRY.values()}) == len(REGISTRY)
    # diagnosis.md's vocabulary, in the order of the joint parameter vector
    assert list(REGISTRY)[:4] == ["ground_effect", "body_drag", "wind", "mass_error"]


@pytest.mark.parametrize("name", list(REGISTRY))
def test_entry_is_complete(name, vcfg):
    e = REGISTRY[name]
    assert e.description and e.kind in ("physics", "sensor") and e.channels
    params = e.params(vcfg)
    assert params, "an effect with no parameter cannot be fitted"
    for p in params:
        lo, hi = p.plausible_range
        assert p.lo < p.hi and p.scale > 0 and p.lo <= lo < hi <= p.hi, p
        assert p.start is None or p.lo <= p.start <= p.hi
    if e.kind == "physics":
        entry = getattr(EnvironmentConfig(), name)
        assert entry.enabled is False                      # off unless a config switches it on
    else:
        assert e.config is None and name not in EnvironmentConfig.model_fields
    # its sentence reads for its proof values (the Qball's generator mission)
    values = {p.name: p.nominal for p in params} if vcfg.vehicle.name != "qball_x4" else e.proof.values
    std = {k: 0.01 * abs(v) + 1e-6 for k, v in values.items()}
    text = e.sentence(values, std, vehicle_context(vcfg))
    assert isinstance(text, str) and len(text) > 40


@pytest.mark.parametrize("name", list(REGISTRY))
def test_proof_case_fits_its_parameters(name, cfg):
    e = REGISTRY[name]
    params = {p.name: p for p in e.params(cfg)}
    assert set(e.proof.values) == set(params)
    assert set(e.proof.tolerance) <= set(params) and all(t > 0 for t in e.proof.tolerance.values())
    for k, v in e.proof.values.items():
        lo, hi = params[k].plausible_range
        assert lo <= v <= hi, f"{name}.{k} = {v} is not a plausible vehicle"
    assert name in case_names()                          # the generator hides each effect once


@pytest.mark.parametrize("name", list(REGISTRY))
def test_simulator_and_diagnosis_apply_the_same_term(name, cfg):
    """Switched on through its config patch, the simulator's true quantities are the diagnosis' for those values."""
    e = REGISTRY[name]
    vb = Vocabulary(cfg)
    theta = vb.nominal.copy()
    values = e.proof.values
    theta[vb.slices[name]] = [values[p.name] for p in vb[name].params]
    diag = vb.quantities(theta)
    patched = apply_overrides(cfg, e.to_patch({**values, **e.proof.extras}, cfg), f"effect {name}")
    sim = true_quantities(patched) if e.kind == "physics" else Quantities.nominal(patched)
    assert _same(sim, diag)
    # and it does something: the proof values move the quantities away from nominal
    assert not _same(diag, vb.quantities(vb.nominal))


def test_nominal_parameters_are_the_nominal_model(vcfg):
    vb = Vocabulary(vcfg)
    assert _same(vb.quantities(vb.nominal), Quantities.nominal(vcfg))
    assert _same(true_quantities(vcfg), Quantities.nominal(vcfg))


def test_per_rotor_effects_follow_the_rotor_count(tmp_path):
    cf = load_sim_config(vehicle=VEHICLES["crazyflie"])
    vb = Vocabulary(cf)
    assert [p.name for p in vb["motor_gain_mismatch"].params] == ["d1", "d2", "d3", "d4"]
    assert vb["motor_lag_mismatch"].params[0].nominal == pytest.approx(15.47)


def test_a_fitted_value_a_rounding_past_its_bound_is_the_bound():
    """A fit ending on kxy = 0 can return -1e-18 (start + z * scale): the replay flies the bound, not an error."""
    from sim.config import load_sim_config
    from sim.diagnosis.canonical import apply_effects
    c = apply_effects(load_sim_config(), {"body_drag": {"kxy": -1e-18, "kz": 0.01}})
    assert c.environment.body_drag.kxy == 0.0 and c.environment.body_drag.kz == 0.01
