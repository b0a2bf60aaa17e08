"""A fitted value the replay's configuration refuses never ends a diagnosis (issue 26: B5 failed at 92 %).

`qball diagnose` on a NanoBench flight against its calibrated vehicle once ended with
"field 'environment.idle_offset.idle': Input should be greater than or equal to 0": the idle
offset's search range went 0.4 of the command span below the Crazyflie's onset of 0, a
negative onset the effect's own configuration refuses.  Now every search range lies inside
its configuration's constraints, and if a refusal still happens the replay says so in words.
"""
import json
from pathlib import Path

import annotated_types as at
import numpy as np
import pytest

from sim.config import CONFIG_DIR, ConfigError, load_sim_config
from sim.diagnosis import pipeline
from sim.diagnosis.canonical import apply_effects
from sim.diagnosis.effects import Vocabulary
from sim.effects import REGISTRY

VEHICLES = {"qball": None, "crazyflie": CONFIG_DIR / "vehicle" / "crazyflie21.yaml"}
NANOBENCH = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "nanobench"


def _field_bounds(config, name):
    lo, hi = -np.inf, np.inf
    for m in config.model_fields[name].metadata:
        if isinstance(m, (at.Ge, at.Gt)):
            lo = max(lo, m.ge if isinstance(m, at.Ge) else m.gt)
        if isinstance(m, (at.Le, at.Lt)):
            hi = min(hi, m.le if isinstance(m, at.Le) else m.lt)
    return lo, hi


@pytest.mark.parametrize("vehicle", list(VEHICLES))
@pytest.mark.parametrize("name", [n for n, e in REGISTRY.items() if e.config is not None])
def test_every_search_range_lies_inside_the_effects_configuration(name, vehicle):
    cfg = load_sim_config(vehicle=VEHICLES[vehicle])
    e = REGISTRY[name]
    for p in e.params(cfg):
        if p.name not in e.config.model_fields:
            continue
        lo, hi = _field_bounds(e.config, p.name)
        assert lo <= p.lo and p.hi <= hi, f"{name}.{p.name}: search [{p.lo}, {p.hi}] outside the config's [{lo}, {hi}]"
        # the search bounds themselves are configurations the simulator takes
        for x in (p.lo, p.hi):
            if not (x == lo and any(isinstance(m, at.Gt) for m in e.config.model_fields[p.name].metadata)):
                apply_effects(cfg, {name: {**{q.name: q.nominal for q in e.params(cfg)}, p.name: x}}, "test")


def test_the_crazyflie_idle_onset_is_searched_from_command_zero_up():
    cfg = load_sim_config(vehicle=VEHICLES["crazyflie"])
    vb = Vocabulary(cfg)
    sl = vb.slices["idle_offset"]
    assert vb.lo[sl][0] == 0.0 and vb.nominal[sl][0] == 0.0       # its onset is command 0, its lowest
    # a value a fit might end on (the old lower bound, -0.4 of the span) is clipped onto the bound, not refused
    out = apply_effects(cfg, {"idle_offset": {"idle": -0.4 * 65535.0}}, "replay")
    assert out.environment.idle_offset.idle == 0.0


def test_a_refused_replay_is_said_in_words_and_the_diagnosis_ends(monkeypatch):
    from sim.diagnosis.generate import generate_cases
    rec = generate_cases(0, names=["wind"])[0].recording

    def refuse(model, vb, theta_for_start, names, st):
        if names:
            raise ConfigError("replay: field 'environment.wind.fx_n': not a number")
        return {}
    monkeypatch.setattr(pipeline, "run_replays", refuse)
    res = pipeline.diagnose(rec)
    assert res["findings"]                                          # the findings stand
    assert "cannot be flown" in res["unexplained"]["replay"]["refused"]
    assert "environment.wind.fx_n" in res["unexplained"]["replay"]["refused"]


@pytest.mark.slow
@pytest.mark.skipif(not NANOBENCH.is_dir(), reason=f"real flights not found at {NANOBENCH}")
def test_the_helix_diagnosed_against_its_calibrated_vehicle_ends_without_error(tmp_path):
    """The flight that failed at 92 %: B5 against the vehicle calibrated on B2 rep 1."""
    from backend.cli import main
    cf = CONFIG_DIR / "vehicle" / "crazyflie21.yaml"
    assert main(["calibrate", str(NANOBENCH / "B2_circle_slow_rep1.csv.gz"), "--vehicle", str(cf),
                 "--validate", str(NANOBENCH / "B2_circle_slow_rep2.csv.gz"), "--out", str(tmp_path / "cf.yaml"),
                 "--quiet"]) == 0
    assert main(["diagnose", str(NANOBENCH / "B5_helix_rep1.csv.gz"), "--vehicle", str(tmp_path / "cf.yaml"),
                 "--json", str(tmp_path / "d.json"), "--quiet"]) == 0
    res = json.loads((tmp_path / "d.json").read_text())
    assert res["unexplained"]["replay"].get("replays", 0) > 0 or "refused" in res["unexplained"]["replay"]
    for f in res["findings"]:
        if f["effect"] == "idle_offset":
            assert f["parameters"]["idle"] >= 0.0
