// Gains from a flight: "Tune from this flight" on a recording, its proposal, the values to apply, known-good gains,
// a flight's step responses and the gains it flew with.  Loaded after app.js; uses its api(), say(), log(),
// renderGains() and gainsInForce.  Nothing is applied unless the operator ticks values and presses Apply.
"use strict";

const QTune = (() => {
  const KNOWN_GOOD = "known-good";
  const el = (id) => document.getElementById(id);
  let job = null;          // the tune job shown
  let proposal = null;     // its proposed gains (nested object)

  function leaves(o, p = "") {
    return Object.entries(o || {}).flatMap(([k, v]) => (v && typeof v === "object" && !Array.isArray(v)
      ? leaves(v, p + k + ".") : [[p + k, v]]));
  }
  const same = (a, b) => JSON.stringify(a) === JSON.stringify(b);
  const fmt = (v) => (typeof v === "number" ? Number(v.toPrecision(5)).toString() : Array.isArray(v) ? `[${v.map(fmt)}]` : String(v));
  const num = (v, d = 1) => (v == null ? "-" : Number(v).toFixed(d));
  const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c]));

  function panel() {
    let p = el("tune-panel");
    if (!p) {
      p = document.createElement("div");
      p.id = "tune-panel";
      p.innerHTML = `<h3>Gains from a flight</h3>
        <div class="row"><button id="tune-save-good">Keep the gains in force as known-good</button>
        <button id="tune-return-good">Return to the known-good gains</button></div>
        <div id="tune-status" class="msg"></div><div id="tune-body"></div>`;
      el("tab-recordings").appendChild(p);
      el("tune-save-good").onclick = async () => {
        try { await api("POST", `/api/params/presets/${KNOWN_GOOD}`); say("tune-status", "the gains in force are kept as known-good"); log("Known-good gains saved"); }
        catch (e) { say("tune-status", e.message, false); }
      };
      el("tune-return-good").onclick = async () => {
        try {
          renderGains(await api("POST", `/api/params/presets/${KNOWN_GOOD}/load`));
          if (proposal) await renderProposal(job);
          say("tune-status", "the known-good gains are in force again"); log("Returned to the known-good gains");
        } catch (e) { say("tune-status", e.status === 404 ? "no known-good gains kept yet: keep the gains in force first" : e.message, false); }
      };
    }
    return p;
  }

  async function start(name) {
    panel();
    say("tune-status", `tuning from ${name}: identifying the vehicle, designing the loops, flying the candidates...`);
    el("tune-body").innerHTML = "";
    let s;
    try { s = await api("POST", `/api/tune?recording=${encodeURIComponent(name)}`); }
    catch (e) { return say("tune-status", e.message, false); }
    follow(s.job);
  }

  async function follow(id) {
    for (;;) {
      let s;
      try { s = await api("GET", `/api/tune/${id}`); } catch (e) { return say("tune-status", e.message, false); }
      el("tune-panel").dataset.status = s.status;
      if (s.status === "done") { job = s; return renderProposal(s); }
      if (s.status === "failed" || s.status === "cancelled") return say("tune-status", `the tune ${s.status}: ${s.error}`, false);
      say("tune-status", `tuning from ${s.recording}: ${(100 * s.progress).toFixed(0)} % ${s.message || ""}`);
      await new Promise((r) => setTimeout(r, 1000));
    }
  }

  async function renderProposal(s) {
    const rep = s.result.report;
    proposal = s.result.gains;
    let force = gainsInForce;
    try { force = await api("GET", "/api/params"); } catch (e) { /* keep the last known */ }
    const inForce = new Map(leaves(force)), tuned = new Map(leaves(proposal));
    const rows = [...tuned].filter(([k, v]) => inForce.has(k) && !same(inForce.get(k), v));
    say("tune-status", `proposal from ${s.recording}: ${rows.length} value${rows.length === 1 ? "" : "s"} differ from the gains in force; none is applied until you tick it and press Apply`);
    const dec = rep.decisions.map((d) => `<li class="${d.tuned ? "tuned" : "kept"}"><b>${esc(d.loop)}</b> ${d.tuned ? "tuned" : "kept"}: ${esc(d.why)}</li>`).join("");
    const loops = rep.loops.current.map((a, i) => {
      const b = rep.loops.proposed[i];
      return `<tr><td>${esc(a.loop)}</td><td>${num(a.phase_margin_deg)} → ${num(b.phase_margin_deg)}</td>` +
        `<td>${num(a.gain_margin_db)} → ${num(b.gain_margin_db)}</td><td>${num(a.crossover_rad_s, 2)} → ${num(b.crossover_rad_s, 2)}</td>` +
        `<td>${num(a.rise_s, 2)} → ${num(b.rise_s, 2)}</td><td>${num(a.overshoot_pct, 0)} → ${num(b.overshoot_pct, 0)}</td>` +
        `<td>${num(a.settling_s, 2)} → ${num(b.settling_s, 2)}</td></tr>`;
    }).join("");
    const pr = rep.prediction;
    const change = rows.map(([k, v]) => `<tr class="diff" data-path="${esc(k)}"><td><input type="checkbox" name="${esc(k)}" aria-label="apply ${esc(k)}"></td>` +
      `<td>${esc(k)}</td><td>${esc(fmt(inForce.get(k)))}</td><td class="proposed">${esc(fmt(v))}</td></tr>`).join("");
    el("tune-body").innerHTML =
      `<ul class="tune-decisions">${dec}</ul>` +
      `<p>Predicted ${esc(pr.mission)} (seed ${pr.seed}) on the identified vehicle: cross-track RMS ${num(1000 * pr.current.rms_cross_track_m)} → ${num(1000 * pr.proposed.rms_cross_track_m)} mm, ` +
      `max ${num(1000 * pr.current.max_cross_track_m)} → ${num(1000 * pr.proposed.max_cross_track_m)} mm.</p>` +
      `<img id="tune-steps" alt="step responses: flown against the current and the proposed gains' predictions" src="${s.steps}">` +
      `<table class="tune-loops"><thead><tr><th>loop (identified vehicle)</th><th>phase margin, deg</th><th>gain margin, dB</th><th>crossover, rad/s</th><th>rise, s</th><th>overshoot, %</th><th>settling, s</th></tr></thead><tbody>${loops}</tbody></table>` +
      (rows.length
        ? `<table id="tune-changes"><thead><tr><th><input type="checkbox" id="tune-all" aria-label="tick all"></th><th>gain</th><th>in force</th><th>proposed</th></tr></thead><tbody>${change}</tbody></table>` +
          `<button id="tune-apply">Apply the ticked values</button>`
        : "<p>Nothing differs from the gains in force.</p>") +
      (rep.interlocks.length ? `<p class="msg error">The station would refuse: ${rep.interlocks.map(esc).join("; ")}</p>` : "");
    const all = el("tune-all");
    if (all) all.onchange = () => { for (const c of el("tune-changes").querySelectorAll("tbody input")) c.checked = all.checked; };
    const apply = el("tune-apply");
    if (apply) apply.onclick = applyTicked;
  }

  async function applyTicked() {
    const ticked = [...el("tune-changes").querySelectorAll("tbody input:checked")].map((c) => c.name);
    if (!ticked.length) return say("tune-status", "tick the values to apply first", false);
    const values = new Map(leaves(proposal)), patch = {};
    for (const path of ticked) {
      const keys = path.split(".");
      let o = patch;
      for (const k of keys.slice(0, -1)) o = o[k] = o[k] || {};
      o[keys[keys.length - 1]] = values.get(path);
    }
    try {
      renderGains(await api("PATCH", "/api/params", patch));       // the gain path: bounds, stability, the link's confirmation
      const what = ticked.map((p) => `${p} = ${fmt(values.get(p))}`).join(", ");
      await renderProposal(job);                                   // what still differs from the gains in force
      say("tune-status", "applied, in force now: " + what);
      log("Tuned gains applied: " + what);
    } catch (e) { say("tune-status", "refused, the gains in force stay:\n" + e.message, false); }
  }

  function decorateRow(tr, name) {
    const b = document.createElement("button");
    b.textContent = "Tune from this flight";
    b.className = "tune-from";
    b.onclick = () => start(name);
    tr.lastChild.appendChild(b);
  }

  // the recording's detail: its step responses (on demand, a worker job) and the gains it flew with
  function showRecording(name, d) {
    const box = el("rec-detail");
    const div = document.createElement("div");
    div.className = "rec-tune";
    div.innerHTML = `<button class="rec-steps">Step response</button> <button class="rec-gains">Gains of this flight</button>` +
      `<label>compare with <select class="rec-compare"><option value="">the gains in force</option></select></label><div class="rec-tune-out"></div>`;
    box.appendChild(div);
    const out = div.querySelector(".rec-tune-out");
    div.querySelector(".rec-steps").onclick = () => {
      out.innerHTML = `<img class="rec-steps-img" alt="step responses of ${esc(name)}: flown against the design" src="/api/recordings/${encodeURIComponent(name)}/step_response?figure=true">`;
    };
    const sel = div.querySelector(".rec-compare");
    for (const tr of el("recordings").children) if (tr.dataset.name && tr.dataset.name !== name) sel.add(new Option(tr.dataset.name, tr.dataset.name));
    div.querySelector(".rec-gains").onclick = async () => {
      const mine = d.meta.gains ? JSON.parse(d.meta.gains) : null;
      if (!mine) { out.textContent = "this recording does not carry its gains (recorded before they were written in the header)"; return; }
      let other, label;
      if (sel.value) {
        const o = await api("GET", `/api/recordings/${encodeURIComponent(sel.value)}/plot?points=50`);
        other = o.meta.gains ? JSON.parse(o.meta.gains) : null; label = sel.value;
      } else { other = await api("GET", "/api/params"); label = "in force"; }
      const a = new Map(leaves(mine)), b = new Map(leaves(other || {}));
      const rows = [...a].filter(([k, v]) => !same(v, b.get(k)));
      out.innerHTML = rows.length
        ? `<table class="rec-gains-diff"><thead><tr><th>gain</th><th>${esc(name)}</th><th>${esc(label)}</th></tr></thead><tbody>` +
          rows.map(([k, v]) => `<tr class="diff"><td>${esc(k)}</td><td>${esc(fmt(v))}</td><td>${b.has(k) ? esc(fmt(b.get(k))) : "-"}</td></tr>`).join("") + "</tbody></table>"
        : `<p>The same gains as ${esc(label)}.</p>`;
    };
  }

  return { start, decorateRow, showRecording };
})();
window.QTune = QTune;
