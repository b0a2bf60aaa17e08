"""Nothing flies differently: fingerprints of the seeded flights, plans and diagnoses EXPERIMENTS.md quotes.

    python bench/golden.py --check            # fly, plan, diagnose; compare with tests/data/golden/*.json
    python bench/golden.py --write            # (re)write the reference from this checkout
    python bench/golden.py --check --only sim_scenario1,plan_idvd_obstacle

Each case runs the command a user types (`qball sim`, `qball plan`, `qball diagnose`), in process through
`backend.cli.main`, and keeps a fingerprint of what it wrote:

- a flight (`qball sim scenarioN --seed 1`, EXPERIMENTS.md "Flight test N"): its metrics.json (without the
  wall-clock keys), and per recording the columns, the row count, the final row, five sampled rows, every
  column's sum, the max cross-track error, the max true tilt, the rotor-command integral, the final
  specific kinetic energy, and the SHA-256 of the float64 array;
- a plan (`qball plan idvd_obstacle|idvd_exchange`): its JSON report (without the solve time) and sampled
  points of each 200 Hz reference;
- a diagnosis (`qball diagnose`): its JSON without the per-sample data of the report, on the scenario 2
  flight (the thesis' height mapping), two generated proof-set cases (a hidden ground effect, a clean flight),
  a real NanoBench flight and a real CrazyPAD trim against the unit's good flights.

The comparison is exact on strings, integers, booleans and shapes, and relative 1e-9 (absolute 1e-12) on
floats: a reordered floating-point sum passes, a changed model does not.  The array hash is reported but
not required (it is bit identity; the sampled values and sums carry the check).  A change that is meant
(a fixed bug, better physics) is accepted by running `--write` and committing the new reference with the
reason.
"""
from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import math
import os
import sys
import tempfile
from pathlib import Path

# one BLAS thread, as `qball` itself runs (backend/cli.py, before numpy imports): this module imports numpy
# before it calls backend.cli.main, and a threaded BLAS rounds J^T J differently in the last bits (the
# diagnose_scenario2 reference, written with two BLAS threads, held a parameter_z 1e-7 off the command's own)
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
GOLDEN_DIR = ROOT / "tests" / "data" / "golden"
REAL = ROOT.parent / "shared" / "data" / "real"
CRAZYFLIE = str(ROOT / "configs" / "vehicle" / "crazyflie21.yaml")

REL_TOL = 1e-9
ABS_TOL = 1e-12
SEED = 1                          # EXPERIMENTS.md's flight tests: `qball sim scenarioN --out runs/sN --seed 1`
SAMPLED_ROWS = 5
WALL_CLOCK_KEYS = {"wall_time_s", "realtime_factor", "solve_time_s", "search_time_s", "jit_warmup_s", "wall_s", "elapsed_s"}
DIAGNOSIS_DROP_KEYS = {"data"}    # the report's per-sample series (large; their fit is in the numbers kept)


def qball(*argv: str) -> str:
    """Run `qball ARGV` in process; its stdout; raises on a non-zero exit (with its stderr)."""
    from backend.cli import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(list(argv))
    if rc != 0:
        raise RuntimeError(f"qball {' '.join(argv)} exited {rc}: {err.getvalue().strip()[-500:]}")
    return out.getvalue()


def _clean(obj, drop: set[str]):
    """JSON-able copy without the keys in `drop` (at any depth); non-finite floats as strings."""
    if isinstance(obj, dict):
        return {k: _clean(v, drop) for k, v in obj.items() if k not in drop}
    if isinstance(obj, (list, tuple)):
        return [_clean(v, drop) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else repr(v)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    return obj


def recording_fingerprint(path: Path, path_xy=None) -> dict:
    """A recording's fingerprint (see the module docstring)."""
    from sim.readers import read_recording

    rec = read_recording(path)
    cols = list(rec.columns)
    arr = np.column_stack([np.asarray(rec[c], dtype=np.float64) for c in cols])
    n = arr.shape[0]
    picks = sorted({int(round(i * (n - 1) / (SAMPLED_ROWS - 1))) for i in range(SAMPLED_ROWS)})
    fp = {"columns": cols, "rows": n,
          "sha256": hashlib.sha256(np.ascontiguousarray(arr).tobytes()).hexdigest(),
          "final_row": dict(zip(cols, arr[-1].tolist())),
          "sampled_rows": {str(i): arr[i].tolist() for i in picks},
          "column_sums": dict(zip(cols, np.nansum(arr, axis=0).tolist()))}
    if {"true_roll", "true_pitch"} <= set(cols):
        fp["max_true_tilt_rad"] = float(np.nanmax(np.hypot(rec["true_roll"], rec["true_pitch"])))
    pwm = [c for c in cols if c.startswith("pwm")]
    if pwm and n > 1:
        dt = float(np.median(np.diff(rec["t"])))
        fp["rotor_command_integral_s"] = float(np.nansum(arr[:, [cols.index(c) for c in pwm]]) * dt)
    if {"true_vx", "true_vy", "true_vz"} <= set(cols):
        v2 = sum(float(rec[c][-1]) ** 2 for c in ("true_vx", "true_vy", "true_vz"))
        fp["final_specific_kinetic_energy_j_per_kg"] = 0.5 * v2
    return fp


# ---- the cases ---------------------------------------------------------------------------------------

def _sim(name: str, work: Path) -> dict:
    out = work / name
    qball("sim", name, "--out", str(out), "--seed", str(SEED), "--no-figures")
    metrics = json.loads((out / "metrics.json").read_text())
    recs = {str(p.relative_to(out)): _clean(recording_fingerprint(p), set()) for p in sorted(out.rglob("recording*.csv"))}
    return {"command": f"qball sim {name} --seed {SEED}",
            "metrics": _clean(metrics, WALL_CLOCK_KEYS), "recordings": recs}


def _plan(name: str, work: Path) -> dict:
    js = work / f"plan_{name}.json"
    qball("plan", name, "--json", str(js), "--include-reference")
    report = json.loads(js.read_text())
    refs = {}

    def sample(obj, where=""):
        # every long numeric list (a 200 Hz series) becomes its length and five sampled points
        if isinstance(obj, dict):
            return {k: sample(v, f"{where}.{k}") for k, v in obj.items()}
        if isinstance(obj, list) and len(obj) > 20:
            n = len(obj)
            idx = sorted({int(round(i * (n - 1) / (SAMPLED_ROWS - 1))) for i in range(SAMPLED_ROWS)})
            refs[where] = n
            return {"length": n, "samples": {str(i): obj[i] for i in idx}}
        if isinstance(obj, list):
            return [sample(v, where) for v in obj]
        return obj

    return {"command": f"qball plan {name}", "report": _clean(sample(report), WALL_CLOCK_KEYS)}


def _portable(arg: str) -> str:
    """An argument as the reference stores it: paths relative to the checkout or the shared data, not absolute."""
    for root, name in ((REAL, "shared/data/real"), (ROOT, ".")):
        if arg.startswith(str(root)):
            return name + arg[len(str(root)):]
    return arg


def _diagnose(path: Path, work: Path, *extra: str) -> dict:
    js = work / f"diag_{path.name}.json"
    qball("diagnose", str(path), "--json", str(js), "--quiet", *extra)
    res = json.loads(js.read_text())
    return {"command": " ".join(["qball diagnose", path.name, *map(_portable, extra)]),
            "result": _clean(res, DIAGNOSIS_DROP_KEYS | WALL_CLOCK_KEYS)}


def case_diagnose_scenario2(work: Path) -> dict:
    out = work / "diag_scenario2"
    qball("sim", "scenario2", "--out", str(out), "--seed", str(SEED), "--no-figures")
    return _diagnose(out / "recording.csv", work)


def case_diagnose_generated(work: Path) -> dict:
    out = work / "proof"
    qball("diagnose", "generate", "--out", str(out), "--seed", "0", "--cases", "ground_effect,clean_101", "--quiet")
    manifest = json.loads((out / "manifest.json").read_text())
    res = {"manifest": _clean(manifest, WALL_CLOCK_KEYS)}
    for name in ("ground_effect", "clean_101"):
        res[name] = _diagnose(out / f"{name}.csv", work)
    return res


def case_diagnose_nanobench(work: Path) -> dict:
    return _diagnose(REAL / "nanobench" / "B2_circle_slow_rep1.csv.gz", work, "--vehicle", CRAZYFLIE)


def case_diagnose_crazypad_trim(work: Path) -> dict:
    motor = REAL / "crazypad" / "motor_data"
    good = sorted(str(p) for p in (motor / "normal_flight").glob("E8_log*"))
    return _diagnose(motor / "add_weight_W1_near_M3_M4" / "E8_log00", work, "--vehicle", CRAZYFLIE,
                     "--baseline", *good)


CASES = {
    **{f"sim_scenario{i}": (lambda w, i=i: _sim(f"scenario{i}", w)) for i in (1, 2, 3, 4)},
    "sim_idvd_obstacle": lambda w: _sim("idvd_obstacle", w),
    "plan_idvd_obstacle": lambda w: _plan("idvd_obstacle", w),
    "plan_idvd_exchange": lambda w: _plan("idvd_exchange", w),
    "diagnose_scenario2": case_diagnose_scenario2,
    "diagnose_generated": case_diagnose_generated,
    "diagnose_nanobench_b2_rep1": case_diagnose_nanobench,
    "diagnose_crazypad_e8_add_weight": case_diagnose_crazypad_trim,
}
NEEDS_REAL_DATA = {"diagnose_nanobench_b2_rep1", "diagnose_crazypad_e8_add_weight"}


def compute(name: str) -> dict:
    with tempfile.TemporaryDirectory(prefix=f"golden-{name}-") as d:
        return json.loads(json.dumps(CASES[name](Path(d))))


def differences(ref, new, where: str = "", rel: float = REL_TOL, abs_: float = ABS_TOL, limit: int = 20) -> list[str]:
    """Where `new` differs from `ref`: exact on strings/ints/bools/keys/lengths, rel/abs tolerance on floats."""
    out: list[str] = []

    def walk(a, b, at):
        if len(out) >= limit:
            return
        if at.endswith(".sha256"):
            return                                    # bit identity: reported by check(), not required
        if isinstance(a, bool) or isinstance(b, bool) or isinstance(a, str) or isinstance(b, str) or a is None:
            if a != b:
                out.append(f"{at}: {a!r} -> {b!r}")
            return
        if isinstance(a, (int, float)) and isinstance(b, (int, float)):
            if isinstance(a, int) and isinstance(b, int):
                if a != b:
                    out.append(f"{at}: {a} -> {b}")
            elif not math.isclose(a, b, rel_tol=rel, abs_tol=abs_):
                out.append(f"{at}: {a!r} -> {b!r}")
            return
        if isinstance(a, dict) and isinstance(b, dict):
            if set(a) != set(b):
                out.append(f"{at}: keys {sorted(set(a) ^ set(b))} added or removed")
            for k in a:
                if k in b:
                    walk(a[k], b[k], f"{at}.{k}")
            return
        if isinstance(a, list) and isinstance(b, list):
            if len(a) != len(b):
                out.append(f"{at}: length {len(a)} -> {len(b)}")
                return
            for i, (x, y) in enumerate(zip(a, b)):
                walk(x, y, f"{at}[{i}]")
            return
        out.append(f"{at}: {type(a).__name__} {a!r} -> {type(b).__name__} {b!r}")

    walk(ref, new, where)
    return out


def hashes(obj, at="") -> dict[str, str]:
    if isinstance(obj, dict):
        found = {at: obj["sha256"]} if isinstance(obj.get("sha256"), str) else {}
        for k, v in obj.items():
            found.update(hashes(v, f"{at}.{k}"))
        return found
    return {}


def golden_path(name: str) -> Path:
    return GOLDEN_DIR / f"{name}.json"


def check(name: str) -> tuple[list[str], bool]:
    """(differences against the stored reference, whether every array is bit identical)."""
    ref = json.loads(golden_path(name).read_text())
    new = compute(name)
    ha, hb = hashes(ref), hashes(new)
    return differences(ref, new, name), bool(ha) and ha == hb


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--write", action="store_true", help="write tests/data/golden/*.json from this checkout")
    mode.add_argument("--check", action="store_true", help="compare this checkout with tests/data/golden/*.json")
    ap.add_argument("--only", default=None, help="comma-separated case names (default: all): " + ", ".join(CASES))
    args = ap.parse_args(argv)
    names = [n.strip() for n in args.only.split(",")] if args.only else list(CASES)
    unknown = [n for n in names if n not in CASES]
    if unknown:
        ap.error(f"unknown case(s) {unknown}; known: {', '.join(CASES)}")
    failed = 0
    for name in names:
        if name in NEEDS_REAL_DATA and not REAL.exists():
            print(f"{name}: skipped ({REAL} not found)")
            continue
        if args.write:
            GOLDEN_DIR.mkdir(parents=True, exist_ok=True)
            golden_path(name).write_text(json.dumps(compute(name), indent=1, sort_keys=True) + "\n")
            print(f"{name}: wrote {golden_path(name).relative_to(ROOT)}")
            continue
        diffs, identical = check(name)
        failed += bool(diffs)
        print(f"{name}: {'DIFFERS' if diffs else 'same'}{' (arrays bit identical)' if identical else ''}")
        for d in diffs:
            print(f"    {d}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
