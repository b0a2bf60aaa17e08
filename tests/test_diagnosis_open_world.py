"""Physics outside the vocabulary (configs/diagnosis/generator.yaml `open_world`): never called clean, never
explained by an implausible effect, and what would have needed one is reported as a sign of it."""
import pytest

from sim.diagnosis import diagnose
from sim.diagnosis.generate import load_generator_config, open_world_cases
from sim.diagnosis.effects import Vocabulary
from sim.config import load_sim_config

pytestmark = pytest.mark.slow       # generated flights with unmodelled effects, each diagnosed

NAMES = [c.name for c in load_generator_config().open_world]


@pytest.fixture(scope="module")
def results():
    return {c.name: diagnose(c.recording.without_truth(), name=c.name) for c in open_world_cases(0)}


@pytest.mark.parametrize("name", NAMES)
def test_open_world_flight_is_never_clean(results, name):
    res = results[name]
    assert res["verdict"] != "clean"
    if name != "reaction_torque_low_rotor1":
        # (a reaction torque 20 % low on one rotor is the same yaw moment as a thrust difference between the two
        # spin pairs, which the vocabulary has: it is explained that way, plausibly; see docs/experiments/diagnosis.md)
        # ... said as a sign of physics outside the vocabulary, or named by the discovery stage (test_discovery.py)
        assert (res["outside_vocabulary"] or res["unexplained_mismatches"] or res["data"]["anomalies"]
                or res["discovered"])


@pytest.mark.parametrize("name", NAMES)
def test_no_finding_has_an_implausible_parameter(results, name):
    vb = Vocabulary(load_sim_config())
    for f in results[name]["findings"]:
        for p in vb[f["effect"]].params:
            lo, hi = p.plausible_range
            assert lo <= f["parameters"][p.name] <= hi, (f["effect"], p.name, f["parameters"][p.name])


def test_stale_imu_rows_are_said(results):
    res = results["stale_imu_rows"]
    assert any("stale" in a for a in res["data"]["anomalies"])
    assert any("repeat the row before's IMU sample" in n for n in res["data"]["notes"])
