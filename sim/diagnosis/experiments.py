"""The results table of the proof set: `python -m sim.diagnosis.experiments [--seed N] [--out FILE.md]`.

Flies every case of `configs/diagnosis/generator.yaml`, diagnoses it (from the
recording without `true_` columns) and checks it against the truth the way the
tests do: the effect named first (a pair: both in the first two findings), each
parameter within its tolerance, the held-out RMSE of the finding's signal at
least halved; a clean flight: no findings.  Prints a markdown table.
"""
from __future__ import annotations

import argparse
import sys
import time

from sim.diagnosis.pipeline import diagnose
from sim.diagnosis.generate import GeneratedCase, generate_cases, load_generator_config

HALVING = 0.5   # rmse_after <= HALVING * rmse_before


def check(case: GeneratedCase, result: dict) -> dict:
    """What the tests assert, for one case."""
    f = result["findings"]
    names = [x["effect"] for x in f]
    truth = list(case.effects)
    out = {"case": case.name, "kind": case.kind, "truth": truth, "found": names, "problems": []}
    if not truth:
        if names:
            out["problems"].append(f"clean flight gave findings {names}")
        return out
    first = names[:len(truth)]
    if sorted(first) != sorted(truth):
        out["problems"].append(f"named {first}, expected {truth}")
    for e in truth:
        fe = next((x for x in f if x["effect"] == e), None)
        if fe is None:
            continue
        for k, tol in case.tolerance.items():
            if k in fe["parameters"] and k in case.effects[e]:
                err = fe["parameters"][k] - case.effects[e][k]
                if abs(err) > tol:
                    out["problems"].append(f"{e}.{k} = {fe['parameters'][k]:.4g}, true {case.effects[e][k]:.4g} "
                                           f"(tolerance {tol:g})")
        if fe["rmse_after"] > HALVING * fe["rmse_before"]:
            out["problems"].append(f"{e}: held-out RMSE {fe['rmse_before']:.3g} -> {fe['rmse_after']:.3g}, not halved")
    return out


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def table(rows: list[tuple[GeneratedCase, dict, dict]]) -> str:
    lines = ["| case | kind | effect | true | estimated (± 1 std) | signal | held-out RMSE before → after | "
             "nearly as good | tracking vs clean twin (m) | result |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for case, res, chk in rows:
        conceal = f"{case.tracking_error_m:.3f} / {case.clean_tracking_error_m:.3f}"
        verdict = "pass" if not chk["problems"] else "FAIL: " + "; ".join(chk["problems"])
        if not case.effects:
            found = ", ".join(chk["found"]) or "no findings"
            lines.append(f"| {case.name} | {case.kind} | (none) | | {found} | | | | {conceal} | {verdict} |")
            continue
        for e, true in case.effects.items():
            fe = next((x for x in res["findings"] if x["effect"] == e), None)
            tr = ", ".join(f"{k} {_fmt(v)}" for k, v in true.items() if k != "gust_std_n")
            if fe is None:
                lines.append(f"| {case.name} | {case.kind} | {e} | {tr} | not found ({', '.join(chk['found'])}) "
                             f"| | | | {conceal} | {verdict} |")
                continue
            est = ", ".join(f"{k} {_fmt(v)} ± {_fmt(fe['uncertainty'][k])}" for k, v in fe["parameters"].items())
            rm = f"{_fmt(fe['rmse_before'])} → {_fmt(fe['rmse_after'])} {fe['unit']}"
            alt = ", ".join(fe.get("indistinguishable_from", [])) or "–"
            lines.append(f"| {case.name} | {case.kind} | {e} | {tr} | {est} | {fe['signal']} | {rm} | {alt} | {conceal} "
                         f"| {verdict} |")
    return "\n".join(lines)


def run(seed: int = 0, names=None, verbose: bool = True):
    cases = generate_cases(seed, names=names)
    rows = []
    for c in cases:
        t0 = time.perf_counter()
        try:
            res = diagnose(c.recording, name=c.name)
            chk = check(c, res)
        except ValueError as e:          # DiagnosisError: the recording was refused
            res = {"findings": []}
            chk = {"case": c.name, "kind": c.kind, "truth": list(c.effects), "found": [], "problems": [str(e)]}
        chk["wall_s"] = time.perf_counter() - t0
        rows.append((c, res, chk))
        if verbose:
            print(f"{c.name:28s} {chk['wall_s']:5.1f} s  found {chk['found']}  "
                  f"{'ok' if not chk['problems'] else chk['problems']}", file=sys.stderr)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="write the markdown table here")
    ap.add_argument("--cases", default=None, help="comma-separated case names (default all)")
    a = ap.parse_args(argv)
    rows = run(a.seed, a.cases.split(",") if a.cases else None)
    gc = load_generator_config()
    md = table(rows)
    md += (f"\n\nConcealment: tracking error = RMS of true position minus command while tracking (m); "
           f"concealed when <= {gc.concealment_factor:g} x the clean twin's + {gc.concealment_margin_m:g} m.\n")
    print(md)
    if a.out:
        with open(a.out, "w") as f:
            f.write(md)
    return 0 if all(not r[2]["problems"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
