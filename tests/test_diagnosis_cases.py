"""The proof (diagnosis.md): concealed effects are named, estimated within tolerance, and explain the held-out data.

The generated flights (configs/diagnosis/generator.yaml) are flown once per test
session and diagnosed once (module fixture); they are deterministic (seeded), so
these tests give the same answer every run.
"""
import numpy as np
import pytest

from sim.diagnosis import diagnose
from sim.diagnosis.experiments import HALVING, check
from sim.diagnosis.generate import generate_cases, load_generator_config

pytestmark = pytest.mark.slow       # each case fits the diagnosis to generated flights: minutes in all

SEED = 0
GC = load_generator_config()
EFFECT_CASES = [c.name for c in GC.cases] + [p.name for p in GC.pairs] + \
    [r.name for r in GC.robustness if r.case != "clean"]
CLEAN_CASES = [f"clean_{s}" for s in GC.clean_seeds] + [r.name for r in GC.robustness if r.case == "clean"]


@pytest.fixture(scope="module")
def proof():
    cases = {c.name: c for c in generate_cases(SEED)}
    results = {n: diagnose(c.recording, name=n) for n, c in cases.items()}
    return cases, results


@pytest.mark.parametrize("name", EFFECT_CASES)
def test_effect_is_concealed_by_the_closed_loop(proof, name):
    """Position tracking with the hidden effect is no worse than the clean twin's (same seed, same noise)."""
    c = proof[0][name]
    assert c.tracking_error_m <= GC.concealment_factor * c.clean_tracking_error_m + GC.concealment_margin_m


@pytest.mark.parametrize("name", EFFECT_CASES)
def test_effect_is_named_first(proof, name):
    c, res = proof[0][name], proof[1][name]
    truth = sorted(c.effects)
    assert sorted(f["effect"] for f in res["findings"][:len(truth)]) == truth, res["findings"]


@pytest.mark.parametrize("name", EFFECT_CASES)
def test_parameters_within_tolerance(proof, name):
    c, res = proof[0][name], proof[1][name]
    for e, true in c.effects.items():
        f = next(f for f in res["findings"] if f["effect"] == e)
        for k, tol in c.tolerance.items():
            if k in true:
                assert abs(f["parameters"][k] - true[k]) <= tol, (e, k, f["parameters"][k], true[k])
                assert f["uncertainty"][k] is not None and f["uncertainty"][k] >= 0


@pytest.mark.parametrize("name", EFFECT_CASES)
def test_held_out_fit_improves_by_at_least_half(proof, name):
    c, res = proof[0][name], proof[1][name]
    for f in res["findings"][:len(c.effects)]:
        assert f["rmse_after"] <= HALVING * f["rmse_before"], f
    assert not check(c, res)["problems"]


@pytest.mark.parametrize("name", CLEAN_CASES)
def test_clean_flight_gives_no_findings(proof, name):
    res = proof[1][name]
    assert res["findings"] == []
    assert res["mismatches"] == []


def test_json_has_the_keys_of_diagnosis_md(proof):
    res = proof[1]["ground_effect"]
    assert {"recording", "nominal", "mismatches", "findings", "unexplained_rmse"} <= set(res)
    assert "acc_rmse" in res["nominal"]
    f = res["findings"][0]
    assert {"effect", "parameters", "uncertainty", "rmse_before", "rmse_after", "summary"} <= set(f)
    assert set(f["parameters"]) == set(f["uncertainty"]) == {"radius_m"}
    m = res["mismatches"][0]
    assert {"signal", "t_start", "t_end", "rmse", "regime"} <= set(m)
    assert res["unexplained_rmse"] < res["nominal"]["acc_rmse"]


def test_ground_effect_mismatch_is_located_near_the_floor(proof):
    res = proof[1]["ground_effect"]
    acc_z = [m for m in res["mismatches"] if m["signal"] == "acc_z"]
    assert acc_z and any(m["regime"].startswith("below") and "height" in m["regime"] for m in acc_z)


def test_summary_speaks_plainly(proof):
    s = proof[1]["motor_gain_mismatch"]["findings"][0]["summary"]
    assert "rotor 3" in s.lower() and "7 % less thrust" in s
    assert "K_map" in proof[1]["mocap_height_scale"]["findings"][0]["summary"]


def test_replay_through_the_simulator_improves(proof):
    res = proof[1]["motor_gain_mismatch"]
    assert res["unexplained"]["replay"]["attitude_rmse_deg"] < 0.2 * res["nominal"]["replay"]["attitude_rmse_deg"]


def test_diagnosis_never_reads_true_columns(proof):
    """Garbage in every true_ column changes nothing: the entry point drops them."""
    c = proof[0]["wind"]
    rec = c.recording.slice(np.ones(len(c.recording), bool))
    rng = np.random.default_rng(0)
    for k in rec.names:
        if k.startswith("true_"):
            rec.columns[k] = rng.normal(size=len(rec))
    a = {k: v for k, v in diagnose(rec, name="wind").items() if k != "wall_time_s"}
    b = {k: v for k, v in proof[1]["wind"].items() if k != "wall_time_s"}
    assert a == b
