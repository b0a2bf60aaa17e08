"""A campaign's summary figures (matplotlib PNG) and the diagnosis' detection limits.

`summary_figures(table, out, action)` draws what the table can show: the metrics' spread and their
dependence on each numeric input that varies; for diagnosed campaigns the verdicts per group and, when
effects were hidden at several sizes (`effect_size.EFFECT`), the detection limits: for each effect, the
share of flights whose diagnosis names it, against its size and the flight length, with the false-alarm
rate of the clean flights (no effect hidden).  Shares carry Wilson 95 % intervals (few flights per point).
"""
from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from backend.campaign.spec import is_number

METRICS = ("max_cross_track_error_m", "max_tilt_deg", "final_speed_m_s", "energy_used_j")   # fly_specs keys
WILSON_Z = 1.96
DETECT_SHARE = 0.8         # "named reliably": in at least this share of the flights (7 of 8)
MAX_INPUT_PANELS = 9
BOOKKEEPING = {"flight_id", "group", "mission", "vehicle", "seed", "error", "diag_error"}


def wilson(k: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of a share k / n."""
    if n == 0:
        return (math.nan, math.nan)
    p, z2 = k / n, WILSON_Z ** 2
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = WILSON_Z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    return centre - half, centre + half


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _input_columns(cols: dict) -> list[str]:
    """Numeric input columns that take more than one value."""
    out = []
    for k, v in cols.items():
        if k in BOOKKEEPING or not (k in ("duration_s",) or "." in k or k == "battery_start_v"):
            continue
        vals = {x for x in v if is_number(x)}
        if len(vals) > 1:
            out.append(k)
    return out


def summary_figures(table, out: Path, action: str) -> list[Path]:
    cols = table.to_pydict()
    written = []
    plt = _plt()
    metrics = [m for m in METRICS if m in cols and any(is_number(x) for x in cols[m])]
    if metrics:
        fig, axes = plt.subplots(1, len(metrics), figsize=(4 * len(metrics), 3.2), squeeze=False)
        for ax, m in zip(axes[0], metrics):
            ax.hist([x for x in cols[m] if is_number(x)], bins=30, color="tab:blue")
            ax.set_xlabel(m)
            ax.set_ylabel("flights")
        fig.suptitle(f"{len(cols['flight_id'])} flights")
        fig.tight_layout()
        written.append(_save(fig, out / "metrics_hist.png"))
        inputs = _input_columns(cols)[:MAX_INPUT_PANELS]
        if inputs:
            m = metrics[0]
            n = len(inputs)
            ncol = min(3, n)
            fig, axes = plt.subplots(math.ceil(n / ncol), ncol, figsize=(4 * ncol, 3.2 * math.ceil(n / ncol)),
                                     squeeze=False)
            for ax, k in zip(axes.flat, inputs):
                pts = [(x, y) for x, y in zip(cols[k], cols[m]) if is_number(x) and is_number(y)]
                ax.plot([p[0] for p in pts], [p[1] for p in pts], ".", alpha=0.5)
                ax.set_xlabel(k, fontsize=8)
                ax.set_ylabel(m, fontsize=8)
            for ax in list(axes.flat)[n:]:
                ax.axis("off")
            fig.tight_layout()
            written.append(_save(fig, out / "metrics_vs_inputs.png"))
    if action == "fly_and_diagnose" and "diag_verdict" in cols:
        written.append(verdict_figure(cols, out / "verdicts.png"))
        det = detection_table(cols)
        if det["effects"]:
            written.append(detection_figure(det, out / "detection_limits.png"))
            (out / "detection_limits.md").write_text(detection_markdown(det))
    plt.close("all")
    return written


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=90)
    return path


def verdict_figure(cols: dict, path: Path) -> Path:
    plt = _plt()
    groups = list(dict.fromkeys(cols["group"]))
    verdicts = sorted({v or "error" for v in cols["diag_verdict"]})
    counts = {g: defaultdict(int) for g in groups}
    for g, v in zip(cols["group"], cols["diag_verdict"]):
        counts[g][v or "error"] += 1
    fig, ax = plt.subplots(figsize=(max(5, 0.5 * len(groups) + 2), 3.5))
    bottom = np.zeros(len(groups))
    for v in verdicts:
        h = np.array([counts[g][v] for g in groups], float)
        ax.bar(range(len(groups)), h, bottom=bottom, label=v)
        bottom += h
    ax.set_xticks(range(len(groups)), groups, rotation=60, ha="right", fontsize=7)
    ax.set_ylabel("flights")
    ax.legend(fontsize=7)
    ax.set_title("diagnosis verdicts per group")
    fig.tight_layout()
    return _save(fig, path)


def _length(cols: dict, i: int) -> float:
    """The flight length a row belongs to: its duration_s input, else the mission's measured length."""
    d = (cols.get("duration_s") or [None] * (i + 1))[i]
    return float(d) if is_number(d) else float("nan")


def detection_table(cols: dict) -> dict:
    """{effects: {effect: {(length, size): (named, flights)}}, clean: {length: (flights with findings, flights)}}.

    A flight counts for an effect when that effect alone is hidden (effect_size.EFFECT > 0, every other
    effect_size zero or absent, no effects.* values); clean when no effect is hidden.  "Named" means the
    diagnosis lists the effect among its findings; a false alarm is a clean flight with any finding.
    """
    sizes = {k.split(".", 1)[1]: v for k, v in cols.items() if k.startswith("effect_size.")}
    explicit = [v for k, v in cols.items() if k.startswith("effects.")]
    n = len(cols["flight_id"])
    eff: dict = defaultdict(lambda: defaultdict(lambda: [0, 0]))
    clean: dict = defaultdict(lambda: [0, 0])
    for i in range(n):
        if cols.get("error", [None] * n)[i] or cols.get("diag_error", [None] * n)[i] or cols["diag_verdict"][i] is None:
            continue
        if any(is_number(v[i]) for v in explicit):
            continue
        hidden = [(e, v[i]) for e, v in sizes.items() if is_number(v[i]) and v[i] != 0]
        found = cols["diag_findings"][i] or []
        length = _length(cols, i)
        if not hidden:
            clean[length][0] += bool(found)
            clean[length][1] += 1
        elif len(hidden) == 1:
            e, s = hidden[0]
            eff[e][(length, float(s))][0] += e in found
            eff[e][(length, float(s))][1] += 1
    return {"effects": {e: dict(v) for e, v in eff.items()}, "clean": dict(clean)}


def detection_figure(det: dict, path: Path) -> Path:
    plt = _plt()
    effects = list(det["effects"])
    panels = len(effects) + (1 if det["clean"] else 0)
    ncol = min(4, panels)
    nrow = math.ceil(panels / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.1 * ncol, 2.5 * nrow), squeeze=False, sharey=True)
    lengths = sorted({L for e in effects for (L, _) in det["effects"][e]} | set(det["clean"]))
    colours = {L: plt.cm.viridis(k / max(1, len(lengths) - 1)) for k, L in enumerate(lengths)}
    for ax, e in zip(axes.flat, effects):
        cells = det["effects"][e]
        for L in lengths:
            pts = sorted((s, k, n) for (l2, s), (k, n) in cells.items() if l2 == L)
            if not pts:
                continue
            x = np.array([p[0] for p in pts])
            p = np.array([p[1] / p[2] for p in pts])
            lo_hi = np.array([wilson(k, n) for _, k, n in pts])
            ax.plot(x, p, "o-", color=colours[L], ms=3, label=f"{L:g} s")
            ax.fill_between(x, lo_hi[:, 0], lo_hi[:, 1], color=colours[L], alpha=0.15, lw=0)
        ax.set_title(f"{e}\n1 = {proof_label(e)}", fontsize=7)
        ax.set_ylim(-0.03, 1.03)
        sizes = sorted({s for (_, s) in cells})
        if sizes[0] > 0 and sizes[-1] / sizes[0] >= 4:      # sizes halving step by step
            ax.set_xscale("log", base=2)
            ax.set_xticks(sizes, [_fraction(x) for x in sizes])
            ax.minorticks_off()
        else:
            ax.set_xlim(left=0)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=6, title="flight", title_fontsize=6)
    if det["clean"]:
        ax = axes.flat[len(effects)]
        ls = sorted(det["clean"])
        k = np.array([det["clean"][L][0] for L in ls])
        n = np.array([det["clean"][L][1] for L in ls])
        ci = np.array([wilson(a, b) for a, b in zip(k, n)])
        ax.bar(range(len(ls)), k / n, color=[colours[L] for L in ls],
               yerr=[k / n - ci[:, 0], ci[:, 1] - k / n], capsize=3)
        ax.set_xticks(range(len(ls)), [f"{L:g} s" for L in ls], fontsize=7)
        for x, (a, b) in enumerate(zip(k, n)):
            ax.text(x, ci[x, 1] + 0.03, f"{a}/{b}", ha="center", fontsize=7)
        ax.set_title(f"clean flights: false alarms ({int(n.sum())})", fontsize=8)
    for ax in list(axes.flat)[panels:]:
        ax.axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("size (x proof case)", fontsize=7)
    if det["clean"]:
        axes.flat[len(effects)].set_xlabel("flight length", fontsize=7)
    for ax in axes[:, 0]:
        ax.set_ylabel("P(named)", fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def _fraction(x: float) -> str:
    """1/16 for 0.0625, 2 for 2.0: the size axis' labels."""
    if x >= 1 or x <= 0:
        return f"{x:g}"
    inv = 1 / x
    return f"1/{inv:.0f}" if abs(inv - round(inv)) < 1e-9 else f"{x:g}"


def proof_label(effect: str) -> str:
    """What size 1 is: the effect's proof case, the parameters it moves from the default vehicle's nominal."""
    from sim.config import load_sim_config
    from sim.effects import REGISTRY

    eff = REGISTRY[effect]
    nominal = {p.name: p.nominal for p in eff.params(load_sim_config())}
    moved = [f"{k} {v:g}" for k, v in eff.proof.values.items() if v != nominal.get(k)]
    return ", ".join(moved) or "its proof case"


def detection_limit(cells: dict, length: float) -> float | None:
    """The smallest size from which on every larger size tested is named in at least DETECT_SHARE of flights."""
    sizes = sorted(s for (L, s) in cells if L == length)
    limit = None
    for s in reversed(sizes):
        k, n = cells[(length, s)]
        if n == 0 or k / n < DETECT_SHARE:
            break
        limit = s
    return limit


def detection_markdown(det: dict) -> str:
    """The detection limits as Markdown (the smallest reliably named size per effect and flight length),
    then every cell: named / flights per effect, size and flight length."""
    lengths = sorted({L for cells in det["effects"].values() for (L, _) in cells} | set(det["clean"]))
    cols = " | ".join(f"{L:g} s" for L in lengths)
    out = [f"| effect (size 1 =) | {cols} |", "|" + "---|" * (1 + len(lengths))]
    for e, cells in det["effects"].items():
        lim = [detection_limit(cells, L) for L in lengths]
        out.append(f"| {e} ({proof_label(e)}) | " + " | ".join("not reached" if x is None else _fraction(x)
                                                             for x in lim) + " |")
    if det["clean"]:
        out.append("| clean flights with a finding (false alarms) | " + " | ".join(
            f"{det['clean'][L][0]}/{det['clean'][L][1]}" if L in det["clean"] else "" for L in lengths) + " |")
    head = "| effect (size 1 =) | size (x proof case) | " + " | ".join(f"{L:g} s" for L in lengths) + " |"
    lines = [head, "|" + "---|" * (2 + len(lengths))]
    for e, cells in det["effects"].items():
        for s in sorted({s for (_, s) in cells}):
            row = [f"{cells[(L, s)][0]}/{cells[(L, s)][1]}" if (L, s) in cells else "" for L in lengths]
            lines.append(f"| {e} ({proof_label(e)}) | {_fraction(s)} | " + " | ".join(row) + " |")
    if det["clean"]:
        row = [f"{det['clean'][L][0]}/{det['clean'][L][1]}" if L in det["clean"] else "" for L in lengths]
        lines.append("| clean: flights with a finding | 0 | " + " | ".join(row) + " |")
    return "\n".join(out) + "\n\n" + "\n".join(lines) + "\n"
