"""Nothing flies differently: the seeded flights, IDVD plans and diagnoses EXPERIMENTS.md quotes stay the same.

The reference (`tests/data/golden/*.json`) is written by `python bench/golden.py --write` from a checkout
whose results are the ones EXPERIMENTS.md reports; each case here reruns the user's command and compares
(exact on strings, integers and shapes; relative 1e-9 on floats, so a reordered floating-point sum passes).
A change meant to alter a result is accepted by rewriting the reference with `--write` and saying why in
the commit.
"""
import importlib.util
import math
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("golden", ROOT / "bench" / "golden.py")
golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(golden)


@pytest.mark.slow                 # each case flies, plans or diagnoses: 3-30 s each, about 2.5 min in all
@pytest.mark.parametrize("name", list(golden.CASES))
def test_result_is_the_recorded_one(name):
    if name in golden.NEEDS_REAL_DATA and not golden.REAL.exists():
        pytest.skip(f"{golden.REAL} not found")
    assert golden.golden_path(name).exists(), f"no reference for {name}: run python bench/golden.py --write"
    diffs, _ = golden.check(name)
    assert not diffs, "\n".join(diffs)


def test_every_case_has_a_reference_and_every_reference_a_case():
    stored = {p.stem for p in golden.GOLDEN_DIR.glob("*.json")}
    assert stored == set(golden.CASES)


def test_a_reordered_sum_passes_and_a_changed_result_fails():
    """The comparison itself: float noise of one reordered sum passes; a changed number, verdict or length fails."""
    xs = [0.1 * k + 1e-3 / (k + 1) for k in range(1000)]
    forward, backward = math.fsum(xs[:500]) + sum(xs[500:]), sum(reversed(xs))
    ref = {"verdict": "mass_error", "fit": {"mass_kg": forward}, "rows": 11000, "path": [1.0, 2.0]}
    assert golden.differences(ref, {**ref, "fit": {"mass_kg": backward}}) == []
    assert golden.differences(ref, {**ref, "fit": {"mass_kg": forward * (1 + 1e-6)}})
    assert golden.differences(ref, {**ref, "verdict": "idle_offset"})
    assert golden.differences(ref, {**ref, "rows": 11001})
    assert golden.differences(ref, {**ref, "path": [1.0]})
    assert golden.differences(ref, {k: v for k, v in ref.items() if k != "rows"})


def test_a_recorded_fingerprint_holds_what_experiments_md_quotes():
    """Scenario 1's reference: max cross-track about 0.037 m, x leg rise 2.23 s (EXPERIMENTS.md, flight test 1)."""
    import json

    ref = json.loads(golden.golden_path("sim_scenario1").read_text())
    assert abs(ref["metrics"]["max_cross_track_error_m"] - 0.037) < 0.002
    x = next(s for s in ref["metrics"]["steps"] if s["axis"] == "x")
    assert abs(x["rise_time_s"] - 2.23) < 0.01
    rec = ref["recordings"]["recording.csv"]
    assert rec["rows"] == 11000                       # 55 s at 200 Hz
    assert "true_x" in rec["columns"] and rec["max_true_tilt_rad"] < math.radians(6.0)   # 5 deg limit (+0.6 inner-loop overshoot)
