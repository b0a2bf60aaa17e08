"""The discovery stage's proof table: `python -m sim.diagnosis.discovery_experiments [--seed N] [--out FILE.md]`.

Flies the open-world cases of `configs/diagnosis/generator.yaml` (physics the
vocabulary lacks, flown by the simulator's own models), diagnoses each with and
without the discovery stage, and prints a markdown table: the truth, what the
vocabulary alone says, what the discovery names (estimate against truth),
the held-out RMSE of the entry's signal before and after, and the open-loop
replay's attitude RMSE before and after the discovered terms are flown.
Then the clean flights of `clean_variety`: discovered terms (must be none).
"""
from __future__ import annotations

import argparse
import sys
import time

from sim.diagnosis.generate import clean_variety_cases, open_world_cases
from sim.diagnosis.pipeline import diagnose
from sim.diagnosis.settings import load_settings, without_discovery


def _vocab_only(res: dict) -> str:
    f = [f"{x['effect']} " + ", ".join(f"{k} {v:.3g}" for k, v in x["parameters"].items()) for x in res["findings"]]
    o = [f"({x['effect']}: implausible)" for x in res["outside_vocabulary"]]
    return "; ".join(f + o) or "no findings"


def _estimate(e: dict) -> str:
    if e["kind"] == "transient":
        return (f"rotor {e['rotor']}: {100 * e['loss']:.0f} ± {100 * e['loss_std']:.0f} %, {e['length_s']:.2f} s, "
                f"{e['count']}x every {e['every_s']:.1f} s")
    if e["kind"] == "sensor_lag":
        return f"{e['sensor']} {1000 * e['lag_s']:.1f} ms"
    out = []
    for t in e["terms"]:
        ph = t.get("physical", {})
        v = ph.get("at_hover", ph.get("value", t["coefficient"]))
        unit = ph.get("at_hover_unit", ph.get("unit", ""))
        out.append(f"{t['feature']}: {v:.3g} {unit}")
    return "; ".join(out)


def run(seed: int = 0) -> str:
    off = without_discovery(load_settings())
    lines = ["| case | truth | vocabulary alone | discovered (kind, signal: estimate) | held-out RMSE before → after | "
             "superseded | replay attitude RMSE (deg) before → after | verdict |", "|---|---|---|---|---|---|---|---|"]
    for c in open_world_cases(seed):
        t0 = time.perf_counter()
        base = diagnose(c.recording.without_truth(), name=c.name, settings=off)
        res = diagnose(c.recording.without_truth(), name=c.name)
        truth = c.variant.get("truth") or c.variant.get("description")
        rep = res["discovery"].get("replay")
        rep_s = (f"{rep['before']['attitude_rmse_deg']:.2f} → {rep['after']['attitude_rmse_deg']:.2f}" if rep else "–")
        entries = res["discovered"] or [None]
        for i, e in enumerate(entries):
            first = i == 0
            lines.append("| " + " | ".join([
                c.name if first else "", str(truth) if first else "", _vocab_only(base) if first else "",
                f"{e['kind']}, {e['signal']}: {_estimate(e)}" if e else "none",
                f"{e['held_out']['rmse_before']:.4g} → {e['held_out']['rmse_after']:.4g}" if e else "",
                ", ".join(s["effect"] for s in res["discovery"]["superseded"]) if first else "",
                rep_s if first else "", res["verdict"] if first else ""]) + " |")
        print(f"{c.name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    n_terms = 0
    cases = clean_variety_cases(seed)
    for c in cases:
        res = diagnose(c.recording.without_truth(), name=c.name)
        n_terms += len(res["discovered"]) + len(res["discovery"]["superseded"])
    lines.append("")
    missions = ", ".join(sorted({c.variant["mission"] for c in cases}))
    noise = ", x".join(sorted({"%g" % c.variant["noise_factor"] for c in cases}))
    lines.append(f"Clean flights (clean_variety, {len(cases)}: missions {missions}, noise x{noise}): "
                 f"{n_terms} discovered entries or superseded findings.")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="write the markdown table here")
    a = ap.parse_args(argv)
    text = run(a.seed)
    print(text)
    if a.out:
        with open(a.out, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
