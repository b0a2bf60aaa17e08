"""`qball campaign` and `qball diagnose --batch`: designs, flight ids, the table on a local cluster and on a
scheduler with two workers on loopback (identical), a killed campaign resumed, bad campaign files, an
archive with a corrupt file."""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from backend.campaign.figures import detection_table, wilson
from backend.campaign.spec import Campaign, design_points, expand, load_campaign
from backend.cli import main

REPO = Path(__file__).resolve().parent.parent
VENV_BIN = Path(sys.executable).parent
# the wall-clock columns are the only ones that differ between two runs of the same flights
WALL = ("fly_wall_s", "diag_wall_s", "wall_s")

SMALL = """
name: small
action: {action}
missions: [hover]
chunk_flights: 2
groups:
  - name: clean
    fixed: {{duration_s: 12}}
    replicates: 2
  - name: weak_rotor
    fixed: {{duration_s: 12, seed: 5}}
    vary:
      effect_size.motor_gain_mismatch: {{values: [0.5, 1.0]}}
  - name: noise
    fixed: {{duration_s: 12, seed: 7}}
    vary:
      sim.sensors.imu.accel_noise_std_m_s2: {{range: [0.02, 0.1]}}
      battery_start_v: {{range: [11.0, 12.5]}}
    design: {{kind: latin_hypercube, samples: 2, seed: 3}}
"""


def write(tmp_path: Path, text: str, name: str = "c.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def table(out: Path) -> dict:
    d = pq.read_table(out / "results.parquet").to_pydict()
    return {k: v for k, v in d.items() if k not in WALL}


def campaign(**kw) -> Campaign:
    base = {"name": "t", "action": "fly", "groups": [{"name": "g"}]}
    base.update(kw)
    return Campaign.model_validate(base)


# ------------------------------------------------------------------------------------------ designs and ids
def test_grid_crosses_values_and_replicates():
    c = campaign(groups=[{"name": "g", "vary": {"duration_s": {"values": [10, 20]},
                                                "effect_size.mass_error": {"values": [0.5, 1, 2]}},
                          "replicates": 2}], missions=["hover", "scenario1"])
    flights = expand(c)
    assert len(flights) == 2 * 2 * 3 * 2
    assert {f["seed"] for f in flights} == {0, 1}
    assert {(f["mission"], f["duration_s"], f["effect_size.mass_error"], f["seed"]) for f in flights} == {
        (m, d, s, r) for m in ("hover", "scenario1") for d in (10.0, 20.0) for s in (0.5, 1.0, 2.0) for r in (0, 1)}


@pytest.mark.parametrize("kind", ["random", "sobol", "latin_hypercube"])
def test_sampled_designs_are_seeded_and_in_range(kind):
    g = {"name": "g", "vary": {"gains.position.kp": {"range": [0.5, 1.0]}, "seed": {"range": [0, 1000]}},
         "design": {"kind": kind, "samples": 8, "seed": 4}}
    a, b = design_points(campaign(groups=[g]).groups[0]), design_points(campaign(groups=[g]).groups[0])
    assert a == b and len(a) == 8
    assert all(0.5 <= p["gains.position.kp"] <= 1.0 and isinstance(p["seed"], int) for p in a)
    other = design_points(campaign(groups=[{**g, "design": {**g["design"], "seed": 5}}]).groups[0])
    assert other != a
    if kind == "latin_hypercube":        # one sample in each eighth of the range
        assert sorted(int((p["gains.position.kp"] - 0.5) / 0.5 * 8) for p in a) == list(range(8))


def test_flight_id_follows_inputs_action_and_file_contents(tmp_path):
    v = tmp_path / "veh.yaml"
    v.write_text((REPO / "configs/vehicle/qball_x4.yaml").read_text())
    c = campaign(vehicles=[str(v)], groups=[{"name": "g", "vary": {"seed": {"values": [1, 2]}}}])
    ids = [f["flight_id"] for f in expand(c)]
    assert ids == [f["flight_id"] for f in expand(c)] and len(set(ids)) == 2
    assert [f["flight_id"] for f in expand(campaign(**{**c.model_dump(), "action": "fly_and_diagnose"}))] != ids
    from backend.campaign import spec

    v.write_text(v.read_text() + "\n# edited\n")
    spec._digest.cache_clear()
    assert [f["flight_id"] for f in expand(c)] != ids


def test_effect_size_scales_the_proof_case():
    from backend.campaign.flights import flight_spec

    spec = flight_spec({"group": "g", "mission": "hover", "vehicle": "", "seed": 0,
                        "effect_size.motor_gain_mismatch": 0.5, "effect_size.battery_sag": 1.0})
    env = spec.sim.environment
    assert env.motor_gain_mismatch.enabled and env.motor_gain_mismatch.d == [0.0, 0.0, -0.035, 0.0]
    # the proof case's half-used pack: 11.6 V of 10.6..12.6 V (configs/vehicle/battery.yaml)
    assert env.battery_sag.enabled and spec.battery_soc == pytest.approx(0.5)
    clean = flight_spec({"group": "g", "mission": "hover", "vehicle": "", "seed": 0,
                         "effect_size.motor_gain_mismatch": 0.0})
    assert not clean.sim.environment.motor_gain_mismatch.enabled and clean.battery_soc == 1.0
    latency = flight_spec({"group": "g", "mission": "hover", "vehicle": "", "seed": 0,
                           "effect_size.mocap_latency": 0.5}).sim.sensors.mocap.latency_s
    nominal = flight_spec({"group": "g", "mission": "hover", "vehicle": "", "seed": 0}).sim.sensors.mocap.latency_s
    assert latency == pytest.approx(nominal + 0.5 * (0.035 - nominal))      # a sensor effect, proof 35 ms


# ------------------------------------------------------------------------------------------ bad files
BAD = [
    ("name: x\naction: fly\ngroups: [{name: g, vary: {effect_size.warp_drive: {values: [1]}}}]\n",
     "groups.0.vary.effect_size.warp_drive", "no effect 'warp_drive'"),
    ("name: x\naction: fly\ngroups: [{name: g, design: {kind: sobol, samples: 6}, "
     "vary: {gains.position.kp: {range: [0.5, 1]}}}]\n", "groups.0.design", "power of 2"),
    ("name: x\naction: hover\ngroups: [{name: g}]\n", "action", "fly"),
    ("name: x\naction: fly\ngroups: [{name: g, vary: {duration_s: {range: [1, 2]}}}]\n",
     "groups.0.vary.duration_s", "grid design needs 'values'"),
    ("name: x\naction: fly\ngroups: [{name: g, fixed: {sim.sensors.imu.accel_noise_std_m_s2: -1}}]\n",
     "sensors.imu.accel_noise_std_m_s2", "greater than or equal to 0"),
    ("name: x\naction: fly\ngroups: [{name: g, fixed: {effects.mass_error.weight: 2}}]\n",
     "effects.mass_error.weight", "no parameter 'weight'"),
    ("name: x\naction: fly\nflights: 3\ngroups: [{name: g}]\n", "flights", "Extra inputs"),
]


@pytest.mark.parametrize("text,field,reason", BAD)
def test_bad_campaign_file_is_one_line_naming_the_field(tmp_path, capsys, text, field, reason):
    path = write(tmp_path, text)
    assert main(["campaign", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert field in err and reason in err and str(path) in err, err


def test_cluster_options_are_checked(tmp_path, capsys):
    path = write(tmp_path, SMALL.format(action="fly"))
    assert main(["campaign", str(path), "--out", str(tmp_path), "--workers", "2", "--scheduler", "tcp://h:1"]) == 2
    assert "--workers" in capsys.readouterr().err
    assert main(["campaign", str(path), "--out", str(tmp_path), "--scheduler", "h:8786"]) == 2
    assert "tcp://HOST:8786" in capsys.readouterr().err


@pytest.mark.slow
def test_unreachable_scheduler_is_one_line(tmp_path, capsys):
    path = write(tmp_path, SMALL.format(action="fly"))
    assert main(["campaign", str(path), "--out", str(tmp_path), "--scheduler", f"tcp://127.0.0.1:{_free_port()}",
                 "--connect-timeout-s", "2", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "cannot connect" in err and err.count("\n") == 1
    assert main(["campaign", str(path), "--out", str(tmp_path), "--scheduler", "tcp://127.0.0.1:1",
                 "--connect-timeout-s", "0"]) == 2
    assert "--connect-timeout-s must be in (0, 3600] s, got 0" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------ figures
def test_wilson_interval_hand_values():
    # k = 0 of n = 10: upper bound z^2 / (n + z^2) = 3.8416 / 13.8416 = 0.2775 (Wilson 1927)
    lo, hi = wilson(0, 10)
    assert lo == pytest.approx(0.0, abs=1e-12) and hi == pytest.approx(0.27753, abs=1e-4)
    lo, hi = wilson(5, 10)                    # symmetric about 1/2
    assert lo + hi == pytest.approx(1.0) and hi == pytest.approx(0.7634, abs=1e-3)


def test_detection_table_counts_named_and_false_alarms():
    cols = {"flight_id": list("abcdefg"), "duration_s": [15.0] * 7,
            "effect_size.mass_error": [1.0, 1.0, 0.5, None, None, 1.0, 0.0],
            "effect_size.wind": [None, None, None, None, None, 1.0, None],
            "diag_verdict": ["explained", "explained", "clean", "clean", "explained", "explained", "clean"],
            "diag_findings": [["mass_error"], ["wind"], [], [], ["wind"], ["mass_error"], []]}
    det = detection_table(cols)
    # two effects hidden at once (row f) belongs to neither curve; size 0 (row g) is a clean flight
    assert det["effects"] == {"mass_error": {(15.0, 1.0): [1, 2], (15.0, 0.5): [0, 1]}}
    assert det["clean"] == {15.0: [1, 3]}


def test_detection_limit_is_the_smallest_size_named_from_there_on():
    from backend.campaign.figures import detection_limit

    cells = {(30.0, 0.25): [8, 8], (30.0, 0.5): [6, 8], (30.0, 1.0): [8, 8], (15.0, 1.0): [7, 8]}
    # 0.25 is named every time, but 0.5 only in 6 of 8 (below 0.8): the limit is 1, not 0.25
    assert detection_limit(cells, 30.0) == 1.0
    assert detection_limit(cells, 15.0) == 1.0
    assert detection_limit({(15.0, 1.0): [6, 8]}, 15.0) is None


# ------------------------------------------------------------------------------------------ end to end
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def loopback_cluster():
    """`dask scheduler` and two `dask worker` processes on 127.0.0.1; stopped (by their pids) afterwards."""
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    dask = str(VENV_BIN / "dask")
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              env=env, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    for _ in range(2):
        procs.append(subprocess.Popen([dask, "worker", addr, "--nthreads", "1", "--no-dashboard",
                                       "--host", "127.0.0.1"], env=env, cwd=REPO,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    from distributed import Client

    try:
        with Client(addr, timeout="60s") as c:
            c.wait_for_workers(2, timeout=120)
        yield addr
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.mark.slow
@pytest.mark.e2e
@pytest.mark.parametrize("action", ["fly", "fly_and_diagnose"])
def test_local_cluster_and_loopback_scheduler_give_identical_tables(tmp_path, capsys, loopback_cluster, action):
    path = write(tmp_path, SMALL.format(action=action))
    assert main(["campaign", str(path), "--out", str(tmp_path / "local"), "--workers", "2", "--quiet"]) == 0
    local = json.loads(capsys.readouterr().out)
    assert main(["campaign", str(path), "--out", str(tmp_path / "remote"), "--scheduler", loopback_cluster,
                 "--quiet"]) == 0
    remote = json.loads(capsys.readouterr().out)
    assert local["flown"] == remote["flown"] == 6 and local["flight_errors"] == 0
    a, b = table(tmp_path / "local"), table(tmp_path / "remote")
    assert a == b
    assert a["flight_id"] == [f["flight_id"] for f in expand(load_campaign(path))]     # campaign order
    assert all(a["all_waypoints_reached"]) and a["airframe"] == ["qball_x4"] * 6
    if action == "fly_and_diagnose":
        named = {s: f for s, f in zip(a["effect_size.motor_gain_mismatch"], a["diag_findings"]) if s}
        assert named == {0.5: ["motor_gain_mismatch"], 1.0: ["motor_gain_mismatch"]}
        assert (tmp_path / "local" / "verdicts.png").stat().st_size > 0
    else:
        assert "diag_verdict" not in a
        assert len(list((tmp_path / "local" / "parts").glob("*.parquet"))) > 1    # fleets of chunk_flights
    # the remote cluster is left as it was: still two workers
    from distributed import Client

    with Client(loopback_cluster, timeout="30s") as c:
        assert len(c.scheduler_info()["workers"]) == 2


# 8 flights, one part each (fly_and_diagnose: one flight per task): the command is killed once 3 parts are
# written (polled every 50 ms, a flight and its diagnosis take seconds), so 3..7 are done and the rest is not
# (16 flew twice as many flights for the same three checks: resumed, untouched parts, identical to a fresh run)
KILL_FLIGHTS = 8
KILL = f"""
name: kill
action: fly_and_diagnose
missions: [hover]
groups:
  - name: clean
    fixed: {{duration_s: 10}}
    replicates: {KILL_FLIGHTS}
"""


@pytest.mark.slow
@pytest.mark.e2e
def test_killed_campaign_resumes_without_reflying(tmp_path, capsys):
    path = write(tmp_path, KILL)
    out = tmp_path / "out"
    proc = subprocess.Popen([str(VENV_BIN / "qball"), "campaign", str(path), "--out", str(out), "--workers", "1",
                             "--quiet"], cwd=REPO, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    parts = out / "parts"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and len(list(parts.glob("*.parquet"))) < 3 and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)          # the command and its local cluster's worker, mid-run
    proc.wait()
    before = {p.name: p.stat().st_mtime_ns for p in parts.glob("*.parquet")}
    assert 3 <= len(before) < KILL_FLIGHTS, "the campaign was not interrupted mid-run"
    assert not (out / "results.parquet").exists()

    assert main(["campaign", str(path), "--out", str(out), "--workers", "1", "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["done_before"] == len(before) and summary["flown"] == KILL_FLIGHTS - len(before)
    assert {p.name: p.stat().st_mtime_ns for p in parts.glob("*.parquet") if p.name in before} == before
    resumed = table(out)
    assert len(resumed["flight_id"]) == KILL_FLIGHTS == len(set(resumed["flight_id"]))

    fresh = tmp_path / "fresh"
    assert main(["campaign", str(path), "--out", str(fresh), "--workers", "1", "--quiet", "--no-figures"]) == 0
    capsys.readouterr()
    assert table(fresh) == resumed
    # a third run flies nothing
    assert main(["campaign", str(path), "--out", str(out), "--quiet"]) == 0
    assert json.loads(capsys.readouterr().out)["flown"] == 0


@pytest.mark.slow
def test_diagnose_batch_archive_with_a_corrupt_file(tmp_path, capsys, loopback_cluster):
    # on the module's running cluster (a local one per command would start and load its workers each time:
    # the local cluster is the identical-tables test's)
    from sim.diagnosis.generate import write_proof_set

    arch = tmp_path / "archive"
    write_proof_set(arch, 0, names=["motor_gain_mismatch", "clean_101"])      # + manifest.json, not a log
    (arch / "day2").mkdir()
    (arch / "day2" / "broken.csv").write_bytes(b"t,pwm1,pwm2\n1,2\n\x00\x01garbage")
    out = arch / "diagnosed"                    # inside the archive: its own parts are not recordings
    assert main(["diagnose", "--batch", str(arch), "--out", str(out), "--scheduler", loopback_cluster, "--quiet"]) == 0
    printed = capsys.readouterr().out
    t = pq.read_table(out / "summary.parquet").to_pydict()
    assert sorted(t["name"]) == ["clean_101.csv", "day2__broken.csv", "motor_gain_mismatch.csv"]
    row = {n: i for i, n in enumerate(t["name"])}
    bad = row["day2__broken.csv"]
    assert "broken.csv" in t["error"][bad] and "\n" not in t["error"][bad]
    assert t["diag_findings"][row["motor_gain_mismatch.csv"]] == ["motor_gain_mismatch"]
    assert t["diag_verdict"][row["clean_101.csv"]] == "clean"
    assert t["recorded_utc"] == sorted(t["recorded_utc"])
    for n in ("clean_101.csv", "motor_gain_mismatch.csv"):
        result = json.loads((out / "reports" / f"{n}.json").read_text())
        assert result["verdict"] == t["diag_verdict"][row[n]]
        assert (out / "reports" / f"{n}.html").stat().st_size > 1000
    assert "1 could not be diagnosed" in printed
    # resumable: a second run diagnoses nothing again
    parts = sorted(p.name for p in (out / "parts").glob("*.parquet"))
    assert main(["diagnose", "--batch", str(arch / "*.csv"), "--out", str(out), "--scheduler", loopback_cluster,
                 "--quiet"]) == 0
    capsys.readouterr()
    assert sorted(p.name for p in (out / "parts").glob("*.parquet")) == parts


def test_diagnose_batch_options(tmp_path, capsys):
    assert main(["diagnose", "--batch", str(tmp_path / "nothing*"), "--out", str(tmp_path)]) == 2
    assert "no files" in capsys.readouterr().err
    assert main(["diagnose", "--batch", str(tmp_path)]) == 2
    assert "--out" in capsys.readouterr().err
    assert main(["diagnose", "x.csv", "--workers", "2"]) == 2
    assert "--batch" in capsys.readouterr().err


@pytest.mark.slow
def test_shipped_detection_campaign_has_2000_flights_that_build():
    from backend.campaign.run import check_flights

    path = REPO / "configs/campaigns/detection_limits.yaml"
    flights = expand(load_campaign(path))
    assert len(flights) >= 2000
    check_flights(flights, path)
    from sim.effects import REGISTRY

    assert {k.split(".", 1)[1] for f in flights for k in f if k.startswith("effect_size.")} == set(REGISTRY)


@pytest.mark.slow
def test_shipped_smoke_campaign(tmp_path, capsys, loopback_cluster):
    out = tmp_path / "smoke"         # on the module's two-worker cluster, not a local one of its own
    assert main(["campaign", str(REPO / "configs/campaigns/smoke.yaml"), "--out", str(out), "--scheduler",
                 loopback_cluster, "--quiet"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["flights"] == summary["flown"] == 20 and summary["flight_errors"] == 0
    t = table(out)
    by_group = {}
    for g, v, f in zip(t["group"], t["diag_verdict"], t["diag_findings"]):
        by_group.setdefault(g, []).append((v, f))
    assert all(v == "clean" for v, _ in by_group["clean"])
    assert all(f == ["motor_gain_mismatch"] for _, f in by_group["weak_rotor"])
    assert all("mass_error" in f for _, f in by_group["noise_and_battery"])
    assert {p.name for p in out.glob("*.png")} >= {"metrics_hist.png", "verdicts.png", "detection_limits.png"}
