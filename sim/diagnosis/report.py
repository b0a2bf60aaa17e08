"""The HTML report of a diagnosis: one self-contained page, plots embedded as base64 PNG.

`render_report(result, recording)` rebuilds the residuals from the recording
and the parameters in `result` (no fitting: the fold parameters of the
cross-validation are in the JSON), then lays out: what to do (the findings'
sentences), the nominal fit and where it is wrong (signal, window, regime),
each finding with its fitted model and before/after overlays on held-out data,
the thesis' height mapping, the short-horizon replays, and the numbers of the
JSON.
"""
from __future__ import annotations

import base64
import html
import io

import numpy as np

from sim.diagnosis.pipeline import Context, load_vehicle_config, replay_fitted
from sim.diagnosis.effects import CHANNEL_INFO
from sim.diagnosis.settings import load_settings
from sim.recording import Recording

CSS = """body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;color:#222;line-height:1.45}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;margin:.6em 0;font-size:.92em}td,th{border:1px solid #ccc;padding:.25em .6em;
text-align:left}th{background:#f3f3f3}.act{background:#fff8e0;border-left:4px solid #e0a000;padding:.5em 1em}
.ok{background:#eef8ee;border-left:4px solid #3a3;padding:.5em 1em}img{max-width:100%}.small{color:#666;font-size:.9em}"""


def _figure(**kw):
    from matplotlib.figure import Figure       # matplotlib loads when a report is drawn, not with the diagnosis

    return Figure(**kw)


def _png(fig) -> str:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=90)
    return f'<img src="data:image/png;base64,{base64.b64encode(buf.getvalue()).decode()}">'


def _fmt(x, digits=4) -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return html.escape(str(x))


def _table(head: list[str], rows: list[list]) -> str:
    h = "".join(f"<th>{html.escape(c)}</th>" for c in head)
    b = "".join("<tr>" + "".join(f"<td>{_fmt(c) if not isinstance(c, str) else html.escape(c)}</td>" for c in r)
                + "</tr>" for r in rows)
    return f"<table><tr>{h}</tr>{b}</table>"


def _series(ctx: Context, res: dict, c: str):
    v = ctx.model.valid[c]
    return ctx.model.times[c][v], res[c][v]


def _nominal_figure(ctx: Context, nominal: dict, result: dict) -> str:
    chans = []
    for m in result["mismatches"]:
        if m["signal"] not in chans:
            chans.append(m["signal"])
    for f in result["findings"]:
        if f["signal"] not in chans:
            chans.append(f["signal"])
    if not chans:
        chans = [c for c in ("acc_z", "ang_acc_x", "gyro_vs_mocap_x", "mocap_z_vs_sonar") if c in nominal]
    chans = chans[:6]
    fig = _figure(figsize=(10, 1.9 * len(chans) + 0.5))
    for i, c in enumerate(chans):
        ax = fig.add_subplot(len(chans), 1, i + 1)
        t, r = _series(ctx, nominal, c)
        ax.plot(t, r, lw=0.6, color="#555")
        for m in result["mismatches"]:
            if m["signal"] == c:
                ax.axvspan(m["t_start"], m["t_end"], color="#e0a000", alpha=0.25)
        ax.set_ylabel(f"{c}\n({CHANNEL_INFO[c][1]})", fontsize=8)
        ax.grid(alpha=0.3)
    ax.set_xlabel("t (s)")
    fig.suptitle("Nominal model: residual (measured minus model); shaded: mismatch windows", fontsize=10)
    return _png(fig)


def _finding_figure(ctx: Context, c: str, before: dict, after: dict, effect: str) -> str:
    t, rb = _series(ctx, before, c)
    _, ra = _series(ctx, after, c)
    fig = _figure(figsize=(10, 2.8))
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(t, rb, lw=0.7, color="#999", label=f"before (RMSE {np.sqrt(np.mean(rb ** 2)):.3g})")
    ax.plot(t, ra, lw=0.7, color="#1f6fb4", label=f"with {effect} (RMSE {np.sqrt(np.mean(ra ** 2)):.3g})")
    ax.set_ylabel(f"{c} ({CHANNEL_INFO[c][1]})")
    ax.set_xlabel("t (s)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(f"Held-out residual of {c}: {CHANNEL_INFO[c][0]}", fontsize=9)
    return _png(fig)


def _height_figure(mapping: dict) -> str | None:
    bands = mapping.get("by_height_command") or mapping.get("bands")
    if not bands:
        return None
    fig = _figure(figsize=(6, 3.2))
    ax = fig.add_subplot(1, 1, 1)
    h = np.array([b["sonar_mean_m"] for b in bands])
    k = np.array([b["k_map"] for b in bands])
    ax.plot(h, k, "o", label="thesis K_map per band (eq. 46-47)")
    sup = mapping.get("superseded_by")
    if sup:
        hh = np.linspace(max(0.1, h.min() * 0.8), h.max() * 1.1, 100)
        ax.plot(hh, hh / (sup["scale"] * hh + sup["offset_m"]), "-",
                label=f"fitted: z / ({sup['scale']:.3f} z {sup['offset_m']:+.3f})")
    ax.set_xlabel("sonar height (m)")
    ax.set_ylabel("K_map = sonar / Optitrack")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _png(fig)


def _replay_figure(nom: dict, fit: dict) -> str | None:
    if not nom or "_t" not in nom:
        return None
    fig = _figure(figsize=(10, 2.6))
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(nom["_t"], nom["_attitude_deg"], "o-", ms=3, lw=0.7, color="#999", label="nominal")
    if fit and "_t" in fit and fit is not nom:
        ax.plot(fit["_t"], fit["_attitude_deg"], "o-", ms=3, lw=0.7, color="#1f6fb4", label="with the findings")
    ax.set_ylabel("attitude error (deg)")
    ax.set_xlabel("replay start t (s)")
    ax.set_title(f"Open-loop replays of the recorded PWM through sim.dynamics, {nom['horizon_s']:g} s horizon "
                 "(held-out parameters)", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _png(fig)


def _discovered_figure(e: dict) -> str:
    p = e["plot"]
    fig = _figure(figsize=(10, 2.6))
    ax = fig.add_subplot(111)
    ax.plot(p["t"], p["before"], lw=0.7, color="#c0392b", label="held-out residual before")
    ax.plot(p["t"], p["after"], lw=0.7, color="#1f6fb4", label="after the discovered " +
            ("fault windows" if e["kind"] == "transient" else "terms"))
    for a, b in e.get("windows", []):
        ax.axvspan(a, b, color="#f0b000", alpha=0.25, lw=0)
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"{e['signal']} ({CHANNEL_INFO[e['signal']][1]})")
    ax.legend(loc="upper right", fontsize=8)
    return _png(fig)


def _discovered_section(result: dict) -> str:
    """Each discovered entry in words, its terms, its held-out fit before and after, and its plot."""
    disc = result.get("discovered") or []
    info = result.get("discovery") or {}
    if not disc and not info.get("superseded") and not info.get("unnamed"):
        return ""
    parts = ["<h2>Discovered: physics the vocabulary lacks</h2>",
             "<p class='small'>Sparse regression (orthogonal matching pursuit) of each signal's held-out residual on a "
             "library of physical features, cross-validated over the same time blocks as the findings; a term is kept "
             "only if it improves held-out data consistently and its size is physically plausible.</p>"]
    for i, e in enumerate(disc, 1):
        parts.append(f"<h3>Discovered {i}: {html.escape(e['kind'])} on {html.escape(e['signal'])}</h3>"
                     f"<p>{html.escape(e['physics'])}</p>")
        parts.append(_table(["feature", "coefficient", "± 1 std"],
                            [[t["feature"], t["coefficient"], t["std"]] for t in e["terms"]]))
        h = e["held_out"]
        parts.append(_table(["signal", "held-out RMSE before", "after", "unit"],
                            [[e["signal"], h["rmse_before"], h["rmse_after"], CHANNEL_INFO[e["signal"]][1]]]))
        if e["kind"] == "transient":
            parts.append("<p class='small'>Windows (s): " + ", ".join(f"{a:.2f}-{b:.2f}" for a, b in e["windows"])
                         + "</p>")
        if e.get("plot"):
            parts.append(_discovered_figure(e))
    rep = info.get("replay")
    if rep:
        b, a = rep["before"], rep["after"]
        parts.append("<h3>Re-simulation with the discovered terms</h3>")
        parts.append(_table(["model", "replays", "attitude RMSE (deg)", "yaw RMSE (deg)", "velocity RMSE (m/s)"],
                            [["vocabulary only", b.get("replays"), b.get("attitude_rmse_deg"), b.get("yaw_rmse_deg"),
                              b.get("velocity_rmse_m_s")],
                             ["with the discovered terms", a.get("replays"), a.get("attitude_rmse_deg"),
                              a.get("yaw_rmse_deg"), a.get("velocity_rmse_m_s")]]))
    for x in info.get("superseded", []):
        parts.append(f"<p>Not a finding: <b>{html.escape(x['effect'])}</b> "
                     f"({html.escape(', '.join(f'{k} = {v:.4g}' for k, v in x['parameters'].items()))}) is superseded by "
                     f"{html.escape(', '.join(x['by']))}: {html.escape(x['reason'])}.</p>")
    for x in info.get("unnamed", []):
        parts.append(f"<p class='small'>A term with no physical reading improves {html.escape(x['signal'])}: "
                     f"{html.escape(x['feature'])} × {x['coefficient']:.3g} ({html.escape(x['reason'])}).</p>")
    return "\n".join(parts)


def render_report(result: dict, recording: Recording, vehicle_cfg=None) -> str:
    """One self-contained HTML page for a diagnosis result of `recording`."""
    from sim.diagnosis.replay import run_replays

    cfg = load_vehicle_config(vehicle_cfg)
    st = load_settings()
    ctx = Context(recording.without_truth(), cfg, st)
    vb = ctx.vocab
    nominal = ctx.model.residuals(vb.nominal, list(ctx.sigma))
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>Diagnosis: {html.escape(result['recording'])}"
             f"</title><style>{CSS}</style></head><body>",
             f"<h1>Sim-vs-real diagnosis: {html.escape(result['recording'])}</h1>"]
    d = result["data"]
    parts.append(f"<p class='small'>{d['duration_s']:.1f} s recorded, {d['airborne_s']:.1f} s airborne, "
                 f"{d['segments']} segment(s), {d['mocap_samples']} motion-capture samples; nominal vehicle "
                 f"{html.escape(d['vehicle'])}. The model is driven by the recorded PWM; the controller that flew "
                 "is not used.</p>")
    for n in d.get("notes", []):
        parts.append(f"<p class='small'>Note: {html.escape(n)}</p>")

    # ------------------------------------------------------------ what to do
    parts.append("<h2>What the data say</h2>")
    if result["findings"]:
        parts.append("<div class='act'><ol>" + "".join(f"<li><b>{html.escape(f['effect'])}</b>: "
                                                        f"{html.escape(f['summary'])}</li>"
                                                        for f in result["findings"]) + "</ol></div>")
    elif not result.get("discovered"):
        parts.append("<div class='ok'>The nominal model fits this recording within the sensor noise: no effect of "
                     "the vocabulary improves the held-out fit. Nothing to change.</div>")
    if result.get("discovered"):
        parts.append("<div class='act'><p>Physics the vocabulary lacks (discovered):</p><ol>" + "".join(
            f"<li><b>{html.escape(e['kind'])}</b> on {html.escape(e['signal'])}: {html.escape(e['physics'])}</li>"
            for e in result["discovered"]) + "</ol></div>")

    # ------------------------------------------------------------ nominal fit
    parts.append("<h2>Nominal model against the data</h2>")
    nm = result["nominal"]
    rows = [[c, CHANNEL_INFO[c][0], nm["by_signal"].get(c), nm["noise"].get(c),
             result["unexplained"]["by_signal"].get(c), CHANNEL_INFO[c][1]] for c in nm["by_signal"]]
    parts.append(_table(["signal", "compares", "nominal RMSE", "noise level", "after findings (held-out)", "unit"],
                        rows))
    parts.append(_nominal_figure(ctx, nominal, result))
    parts.append("<h3>Where the nominal model is wrong</h3>")
    if result["mismatches"]:
        parts.append(_table(["signal", "from (s)", "to (s)", "RMSE", "noise", "unit", "regime"],
                            [[m["signal"], m["t_start"], m["t_end"], m["rmse"], m["noise_rmse"], m["unit"], m["regime"]]
                             for m in result["mismatches"]]))
    else:
        parts.append("<p>No window where a residual exceeds "
                     f"{st.locate.threshold:g} times its noise for {st.locate.min_length_s:g} s or more.</p>")

    # ------------------------------------------------------------ findings
    prev = [vb.nominal.copy()] * st.selection.folds
    prev_res = nominal
    for i, f in enumerate(result["findings"], 1):
        parts.append(f"<h2>Finding {i}: {html.escape(f['effect'])}</h2><p>{html.escape(f['summary'])}</p>")
        rows = [[k, v, f["uncertainty"].get(k), f["nominal_parameters"].get(k)] for k, v in f["parameters"].items()]
        parts.append(_table(["parameter", "fitted", "± 1 std", "nominal"], rows))
        parts.append(_table(["signal", "held-out RMSE before", "after"],
                            [[c, v["rmse_before"], v["rmse_after"]] for c, v in f["rmse_by_signal"].items()]))
        if f["indistinguishable_from"]:
            parts.append(f"<p>Indistinguishable on this flight from: {html.escape(', '.join(f['indistinguishable_from']))}"
                         " (their held-out fits are not significantly different, or within a few per cent); the "
                         "simpler effect is reported.</p>")
        folds = [ctx.theta_from(p) for p in f["cv_fold_parameters"]]
        after = ctx.heldout(folds)
        before = ctx.heldout(prev) if i > 1 else prev_res
        parts.append(_finding_figure(ctx, f["signal"], before, after, f["effect"]))
        prev = folds

    # ------------------------------------------------------------ discovered
    parts.append(_discovered_section(result))

    # ------------------------------------------------------------ height mapping
    hm = result.get("height_mapping", {})
    bands = hm.get("by_height_command") or hm.get("bands")
    if bands:
        parts.append("<h2>Optitrack height mapping (thesis flight test 2)</h2>")
        parts.append(f"<p>{html.escape(hm['method'])}. " + (
            "The fitted mocap_height_scale reproduces every band with one line and supersedes the table."
            if hm.get("superseded_by") else "No height-scale effect was found: K_map stays near 1.") + "</p>")
        parts.append(_table(["height command (m)", "band (m)", "sonar mean (m)", "Optitrack mean (m)", "error (m)",
                             "K_map", "K from fit"],
                            [[b.get("height_cmd_m", "–"), f"{b['band_m'][0]:g}-{b['band_m'][1]:g}", b["sonar_mean_m"],
                              b["optitrack_mean_m"], b["height_error_m"], b["k_map"], b.get("k_fit")] for b in bands]))
        img = _height_figure(hm)
        if img:
            parts.append(img)

    # ------------------------------------------------------------ replays
    names = [f["effect"] for f in result["findings"]]
    rep_nom = run_replays(ctx.model, vb, lambda t: vb.nominal, [], st.replay)
    if rep_nom:
        rep_fit = rep_nom
        if names:
            folds = [ctx.theta_from(p) for p in result["cross_validation"]["fold_parameters"]]
            rep_fit = replay_fitted(ctx.model, vb, lambda t: folds[ctx.fold_of_time(t)], names, st.replay)
        parts.append("<h2>Re-simulation: short-horizon replays</h2>")
        parts.append(_table(["model", "replays", "attitude RMSE (deg)", "yaw RMSE (deg)", "velocity RMSE (m/s)"],
                            [["nominal", rep_nom["replays"], rep_nom["attitude_rmse_deg"], rep_nom["yaw_rmse_deg"],
                              rep_nom["velocity_rmse_m_s"]]] +
                            ([["with the findings", rep_fit["replays"], rep_fit["attitude_rmse_deg"],
                               rep_fit["yaw_rmse_deg"], rep_fit["velocity_rmse_m_s"]]] if names and "replays" in rep_fit
                             else [])))
        if "refused" in rep_fit:
            parts.append(f"<p>Replay with the findings not flown: {html.escape(rep_fit['refused'])}</p>")
        img = _replay_figure(rep_nom, rep_fit)
        if img:
            parts.append(img)

    # ------------------------------------------------------------ how it was decided
    parts.append("<h2>How the findings were chosen</h2><p class='small'>Blocked cross-validation: "
                 f"{ctx.cv.n_blocks} time blocks in {st.selection.folds} folds; an effect is kept when its "
                 f"signals' held-out squared error falls by {100 * st.selection.min_relative_gain:.0f} % or more, "
                 "consistently over the blocks, with a parameter "
                 f"{st.selection.min_parameter_z:g} standard deviations from nominal.</p>")
    rows = []
    for s in result["selection"]["steps"]:
        for e, v in s["cross_validated"].items():
            verdict = "chosen" if s.get("chosen") == e else ("passed, not chosen" if v["accepted"] else "rejected")
            rows.append([s["step"], e, v["relative_gain"], v["z"], v["parameter_z"], verdict,
                         v["reason"] if verdict != "passed, not chosen" else "another effect explained more"])
    if rows:
        parts.append(_table(["step", "effect", "held-out gain", "block z", "parameter z", "", "why"], rows))
    unt = result["selection"]["untestable"]
    if unt:
        parts.append("<p class='small'>Not testable on this recording: " +
                     "; ".join(f"{html.escape(k)} ({html.escape(v)})" for k, v in unt.items()) + ".</p>")
    parts.append(f"<p class='small'>Unexplained after the findings: acceleration RMSE "
                 f"{_fmt(result['unexplained_rmse'])} m/s^2 (held-out).</p></body></html>")
    return "\n".join(parts)
