"""The fit pool (sim/diagnosis/parallel.py): `qball diagnose --jobs` and `qball calibrate --jobs` give the
result of one process, bit for bit; the pool keeps order, loads a shared object once per worker, and its
settings and option refuse bad counts by name."""
import json
import os

import numpy as np
import pytest

from backend.cli import main
from sim.config import ConfigError, load
from sim.diagnosis import parallel
from sim.diagnosis.parallel import FitPool, resolve_jobs
from sim.diagnosis.settings import DIAGNOSIS_DIR, DiagnosisSettings, load_settings
from sim.recording import write_recording


def _square_plus(obj, x):
    return obj["offset"] + x * x


def _worker_state(obj, _):
    """(this worker's pid, how many shared objects it holds)."""
    return os.getpid(), len(parallel._SHARED)


def test_pool_map_keeps_order_and_matches_in_process():
    shared_obj = {"offset": 0.5}
    args = [(float(x),) for x in range(12)]
    serial = FitPool(1)
    want = serial.map(_square_plus, serial.share(shared_obj), args)
    assert want == [0.5 + x * x for x in range(12)]
    with FitPool(2) as pool:
        got = pool.map(_square_plus, pool.share(shared_obj), args)
        assert got == want
        # the shared object went to each worker once: a worker holds it, and one copy per share only
        h = pool.share({"offset": 0.0})
        states = pool.map(_worker_state, h, [(i,) for i in range(8)])
        assert {n for _, n in states} <= {1, 2}
        assert all(pid != os.getpid() for pid, _ in states)


def test_in_process_pool_starts_no_process():
    pool = FitPool(1).start()
    assert pool._ex is None and not pool.parallel
    h = pool.share({"offset": 1.0})
    assert h.path is None and pool.map(_square_plus, h, [(2.0,)]) == [5.0]


def test_job_counts():
    assert resolve_jobs(None, 0) == parallel.default_jobs() >= 1
    assert resolve_jobs(3, 0) == 3 and resolve_jobs(None, 2) == 2
    with pytest.raises(ValueError, match="jobs must be >= 0"):
        resolve_jobs(-1)
    with pytest.raises(ValueError, match="jobs >= 1"):
        FitPool(0)


def test_settings_name_the_bad_field(tmp_path):
    import yaml

    data = yaml.safe_load((DIAGNOSIS_DIR / "diagnosis.yaml").read_text())
    assert load_settings().parallel.station_worker_processes == 1      # the station's worker starts no pool
    data["parallel"]["cli_worker_processes"] = -1
    p = tmp_path / "diagnosis.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="cli_worker_processes"):
        load(DiagnosisSettings, p)


def test_cli_refuses_jobs_below_one(capsys, tmp_path):
    assert main(["diagnose", str(tmp_path / "none.csv"), "--jobs", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--jobs must be >= 1" in err[0]


@pytest.fixture(scope="module")
def short_flight(tmp_path_factory):
    from sim.diagnosis.generate import generate_cases

    c = generate_cases(0, names=["wind"])[0]       # seeded: a closed-loop flight with a hidden wind
    path = tmp_path_factory.mktemp("par") / "wind.csv"
    write_recording(path, c.recording.without_truth())
    return path


@pytest.mark.slow
def test_diagnose_jobs_1_and_2_give_identical_json(short_flight, tmp_path):
    out = {}
    for j in (1, 2):
        js = tmp_path / f"j{j}.json"
        assert main(["diagnose", str(short_flight), "--json", str(js), "--quiet", "--jobs", str(j)]) == 0
        res = json.loads(js.read_text())
        res.pop("wall_time_s")
        out[j] = res
    assert out[1]["findings"] and out[1]["findings"][0]["effect"] == "wind"
    assert len(out[1]["selection"]["steps"]) >= 2          # more than one forward step went through the pool
    assert json.dumps(out[1], sort_keys=True) == json.dumps(out[2], sort_keys=True)


@pytest.mark.slow
def test_calibrate_with_a_pool_is_the_in_process_calibration(tmp_path):
    from sim.config import load_sim_config
    from sim.control.gains import gains_for
    from sim.diagnosis.calibrate import calibrate
    from sim.diagnosis.canonical import apply_effects
    from sim.diagnosis.generate import fly, load_generator_config

    base = load_sim_config()
    own = apply_effects(base, {"motor_gain_mismatch": {"d1": 0.03, "d2": -0.02, "d3": 0.0, "d4": 0.01}})
    mission = load_generator_config().mission
    recs = [fly(mission, own, gains_for(base.vehicle), seed=s).without_truth() for s in (31, 32)]
    serial = calibrate(recs, base, names=["a", "b"])
    with FitPool(2) as pool:
        pooled = calibrate(recs, base, names=["a", "b"], pool=pool)
    assert len(serial.validation) == 2
    assert json.dumps(serial.values, sort_keys=True) == json.dumps(pooled.values, sort_keys=True)
    assert json.dumps(serial.validation, sort_keys=True) == json.dumps(pooled.validation, sort_keys=True)
    assert serial.cost == pooled.cost and np.isfinite(serial.cost)
