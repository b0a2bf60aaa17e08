// Qball-X4 console: telemetry over the WebSocket, commands and parameters over REST. No build step.
"use strict";

const $ = (id) => document.getElementById(id);
const HISTORY_S = 20;
const buf = [];            // telemetry frames of the last HISTORY_S seconds
let lease = sessionStorage.getItem("lease") || "";
let gainsInForce = null;

function headers(json = true) {
  const h = {};
  if (json) h["Content-Type"] = "application/json";
  const tok = $("token").value.trim();
  if (tok) h["Authorization"] = "Bearer " + tok;
  if (lease) h["X-Control-Lease"] = lease;
  return h;
}

function describeError(body, status) {
  if (!body) return `HTTP ${status}`;
  const d = body.detail;
  if (Array.isArray(d)) return d.map((e) => `${(e.loc || []).join(".")}: ${e.msg}`).join("\n");
  return typeof d === "string" ? d : JSON.stringify(d);
}

async function api(method, path, body, opts = {}) {
  const init = { method, headers: headers(!opts.raw) };
  if (body !== undefined) init.body = opts.raw ? body : JSON.stringify(body);
  if (opts.contentType) init.headers["Content-Type"] = opts.contentType;
  const r = await fetch(path, init);
  let data = null;
  try { data = await r.json(); } catch (e) { /* empty body */ }
  if (!r.ok) throw new Error(describeError(data, r.status));
  return data;
}

function say(id, text, ok = true) {
  const el = $(id);
  el.textContent = text;
  el.className = "msg " + (ok ? "ok" : "error");
}

// ---------------------------------------------------------------- telemetry
function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws/telemetry`);
  ws.onopen = () => { $("conn").textContent = "telemetry: live"; $("conn").className = "pill ok"; };
  ws.onclose = () => {
    $("conn").textContent = "telemetry: lost, reconnecting"; $("conn").className = "pill bad";
    setTimeout(connect, 1000);
  };
  ws.onmessage = (ev) => {
    const s = JSON.parse(ev.data);
    buf.push(s);
    while (buf.length && buf[buf.length - 1].t - buf[0].t > HISTORY_S) buf.shift();
    if (buf.length >= 2 && buf[buf.length - 1].t < buf[buf.length - 2].t) buf.splice(0, buf.length - 1); // new flight
    showState(s);
  };
}

function showState(s) {
  $("vehicle-kind").textContent = "vehicle: " + s.vehicle_kind + (s.mission ? ` / ${s.mission}` : "");
  $("fsm").textContent = "state: " + s.fsm_state_name + (s.land_reason_name ? ` (${s.land_reason_name})` : "");
  $("fsm").dataset.state = s.fsm_state_name;
  $("wp").textContent = "waypoint: " + (s.wp_index ?? "?");
  $("wp").dataset.wp = s.wp_index;
  $("battery").textContent = "battery: " + (s.battery_v != null ? s.battery_v.toFixed(2) + " V" : "?");
  const link = s.link || {};
  const what = link.kind || (link.emulated ? "emulator" : link.emulated === false ? "Qball" : "");
  $("link").textContent = "link: " + (link.connected ? "ok" : "LOST") + (what ? ` (${what})` : "") +
    (link.rx_rejected ? `, ${link.rx_rejected} rejected` : "");
  $("link").className = "pill " + (link.connected ? "ok" : "bad");
}

function drawChart(canvas, series, opts = {}) {
  const ctx = canvas.getContext("2d");
  const W = canvas.width, H = canvas.height;
  ctx.clearRect(0, 0, W, H);
  if (buf.length < 2) return;
  const t0 = buf[buf.length - 1].t - HISTORY_S;
  let lo = Infinity, hi = -Infinity;
  for (const s of series) for (const f of buf) {
    const v = s.get(f);
    if (v != null && isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  }
  if (!isFinite(lo)) return;
  if (hi - lo < (opts.minSpan || 0.1)) { const m = (hi + lo) / 2; lo = m - (opts.minSpan || 0.1) / 2; hi = m + (opts.minSpan || 0.1) / 2; }
  const X = (t) => ((t - t0) / HISTORY_S) * W;
  const Y = (v) => H - 4 - ((v - lo) / (hi - lo)) * (H - 8);
  ctx.font = "10px sans-serif"; ctx.fillStyle = "#777";
  ctx.fillText(hi.toFixed(2), 2, 10); ctx.fillText(lo.toFixed(2), 2, H - 2);
  for (const s of series) {
    ctx.strokeStyle = s.color; ctx.setLineDash(s.dash || []); ctx.beginPath();
    let pen = false;
    for (const f of buf) {
      const v = s.get(f);
      if (v == null || !isFinite(v)) { pen = false; continue; }
      if (pen) ctx.lineTo(X(f.t), Y(v)); else { ctx.moveTo(X(f.t), Y(v)); pen = true; }
    }
    ctx.stroke();
  }
  ctx.setLineDash([]);
}

const DEG = 180 / Math.PI;
function drawAll() {
  drawChart($("c-pos"), [
    { get: (f) => f.true_x, color: "#1565c0" }, { get: (f) => f.cmd_x, color: "#1565c0", dash: [4, 3] },
    { get: (f) => f.true_y, color: "#c62828" }, { get: (f) => f.cmd_y, color: "#c62828", dash: [4, 3] }]);
  drawChart($("c-h"), [
    { get: (f) => f.true_z, color: "#2e7d32" }, { get: (f) => f.sonar, color: "#9e9d24" },
    { get: (f) => f.cmd_z, color: "#000", dash: [4, 3] }]);
  drawChart($("c-att"), [
    { get: (f) => f.true_roll * DEG, color: "#1565c0" }, { get: (f) => f.true_pitch * DEG, color: "#c62828" },
    { get: (f) => f.true_yaw * DEG, color: "#6a1b9a" }], { minSpan: 2 });
  drawChart($("c-pwm"), [1, 2, 3, 4].map((i) => ({ get: (f) => f["pwm" + i], color: ["#000", "#c62828", "#1565c0", "#2e7d32"][i - 1] })),
    { minSpan: 0.005 });
  requestAnimationFrame(drawAll);
}

// ---------------------------------------------------------------- missions, commands
async function refreshMissions() {
  const list = await api("GET", "/api/missions");
  const sel = $("mission-list");
  const keep = sel.value;
  sel.innerHTML = "";
  for (const m of list) {
    const o = document.createElement("option");
    o.value = m.name; o.textContent = `${m.name} (${m.kind}${m.waypoints ? ", " + m.waypoints + " wp" : ""})`;
    sel.appendChild(o);
  }
  if (keep) sel.value = keep;
}

async function command(path, body) {
  try {
    const r = await api("POST", path, body);
    say("command-status", `${path.split("/").pop()}: ${JSON.stringify(r)}`);
    return r;
  } catch (e) { say("command-status", e.message, false); }
}

$("acquire").onclick = async () => {
  try {
    const r = await api("POST", "/api/control/acquire", { operator: $("operator").value || "operator" });
    lease = r.lease; sessionStorage.setItem("lease", lease);
    say("control-status", `control held by ${r.operator}`);
  } catch (e) { say("control-status", e.message, false); }
};
$("arm").onclick = async () => { await command("/api/vehicle/arm", { mission: $("mission-list").value }); refreshRecordings(); };
$("takeoff").onclick = () => command("/api/vehicle/takeoff");
$("land").onclick = () => command("/api/vehicle/land");
$("abort").onclick = () => command("/api/vehicle/abort");
$("guidance").onchange = () => command("/api/vehicle/guidance", { source: Number($("guidance").value) });
$("upload").onclick = async () => {
  const text = $("mission-text").value;
  const isJson = text.trim().startsWith("{");
  try {
    const r = await api("POST", "/api/missions", text, { raw: true, contentType: isJson ? "application/json" : "application/yaml" });
    say("upload-status", `stored ${r.stored}`);
    await refreshMissions();
    $("mission-list").value = r.stored;
  } catch (e) { say("upload-status", e.message, false); }
};

// ---------------------------------------------------------------- gains
function renderGains(g) {
  gainsInForce = g;
  const form = $("gains");
  form.innerHTML = "";
  // nested sections become nested fieldsets; an input's name is its dotted path
  const add = (parent, obj, prefix) => {
    for (const [k, v] of Object.entries(obj)) {
      const path = prefix ? `${prefix}.${k}` : k;
      if (v !== null && typeof v === "object" && !Array.isArray(v)) {
        const fs = document.createElement("fieldset");
        fs.innerHTML = `<legend>${k}</legend>`;
        add(fs, v, path);
        parent.appendChild(fs);
      } else {
        const l = document.createElement("label");
        const val = Array.isArray(v) ? v.join(",") : v;
        l.innerHTML = `${k} <input name="${path}" value="${val}" data-kind="${Array.isArray(v) ? "list" : typeof v}">`;
        parent.appendChild(l);
      }
    }
  };
  add(form, g, "");
}

function getPath(obj, path) { return path.split(".").reduce((o, k) => (o == null ? o : o[k]), obj); }
function setPath(obj, path, value) {
  const keys = path.split(".");
  let o = obj;
  for (const k of keys.slice(0, -1)) o = o[k] = o[k] || {};
  o[keys[keys.length - 1]] = value;
}

function changedGains() {
  const patch = {};
  for (const inp of $("gains").querySelectorAll("input")) {
    const old = getPath(gainsInForce, inp.name);
    let v = inp.value.trim();
    if (inp.dataset.kind === "number") v = v === "" || Number.isNaN(Number(v)) ? inp.value : Number(v);
    else if (inp.dataset.kind === "boolean") v = v === "true" ? true : v === "false" ? false : v;
    else if (inp.dataset.kind === "list") v = v.split(",").map(Number);
    if (JSON.stringify(v) !== JSON.stringify(old)) setPath(patch, inp.name, v);
  }
  return patch;
}

$("apply-gains").onclick = async () => {
  const patch = changedGains();
  if (!Object.keys(patch).length) return say("gains-status", "nothing changed");
  try {
    renderGains(await api("PATCH", "/api/params", patch));
    say("gains-status", "applied, in force now: " + JSON.stringify(patch));
  } catch (e) { say("gains-status", "rejected, old gains stay in force:\n" + e.message, false); }
};
$("save-preset").onclick = async () => {
  try { await api("POST", "/api/params/presets/" + encodeURIComponent($("preset-name").value)); refreshPresets(); say("gains-status", "preset saved"); }
  catch (e) { say("gains-status", e.message, false); }
};
$("load-preset").onclick = async () => {
  try { renderGains(await api("POST", `/api/params/presets/${encodeURIComponent($("preset-list").value)}/load`)); say("gains-status", "preset loaded"); }
  catch (e) { say("gains-status", e.message, false); }
};
async function refreshPresets() {
  const sel = $("preset-list");
  sel.innerHTML = "";
  for (const n of await api("GET", "/api/params/presets")) sel.add(new Option(n, n));
}

// ---------------------------------------------------------------- diagnosis
async function followDiagnosis(job) {
  for (;;) {
    const s = await api("GET", `/api/diagnose/${job}`);
    if (s.status === "failed") return say("diag-status", "diagnosis failed: " + s.error, false);
    if (s.status === "done") {
      say("diag-status", `diagnosis of ${s.recording}: done`);
      const r = s.result;
      const items = r.findings.length
        ? r.findings.map((f) => `<li><b>${f.effect}</b> ${JSON.stringify(f.parameters)}: ${f.summary}</li>`).join("")
        : "<li>no findings: the nominal model fits within the noise</li>";
      $("diag-result").innerHTML = `<ul>${items}</ul><a href="${s.report}" target="_blank">full report</a>`;
      return;
    }
    say("diag-status", `diagnosing ${s.recording}: ${(100 * s.progress).toFixed(0)} % ${s.message}`);
    await new Promise((res) => setTimeout(res, 500));
  }
}
async function diagnoseStored(name) {
  try { followDiagnosis((await api("POST", "/api/diagnose?recording=" + encodeURIComponent(name))).job); }
  catch (e) { say("diag-status", e.message, false); }
}
$("diag-upload").onclick = async () => {
  const f = $("diag-file").files[0];
  if (!f) return say("diag-status", "choose a recording file first", false);
  try {
    const r = await api("POST", "/api/diagnose", await f.arrayBuffer(), { raw: true, contentType: "text/csv" });
    followDiagnosis(r.job);
  } catch (e) { say("diag-status", e.message, false); }
};

// ---------------------------------------------------------------- recordings, status
async function refreshRecordings() {
  const ul = $("recordings");
  ul.innerHTML = "";
  for (const r of await api("GET", "/api/recordings")) {
    const li = document.createElement("li");
    li.innerHTML = `<a href="/api/recordings/${encodeURIComponent(r.name)}">${r.name}</a> ${(r.bytes / 1024).toFixed(0)} kB${r.recording_now ? " (recording)" : ""} `;
    if (!r.recording_now) {
      const b = document.createElement("button");
      b.textContent = "diagnose";
      b.onclick = () => diagnoseStored(r.name);
      li.appendChild(b);
    }
    ul.appendChild(li);
  }
}

async function refreshStatus() {
  try {
    const s = await api("GET", "/api/status");
    const l = s.loop;
    $("loop").textContent = `loop: ${l.rate_hz.toFixed(0)} Hz, p99 ${l.tick_p99_ms.toFixed(2)} ms, misses ${l.deadline_misses}`;
    $("loop").className = "pill " + (s.error ? "bad" : "ok");
    if (s.control) $("control-status").textContent = `control: ${s.control.operator} (${s.control.expires_in_s} s)`;
  } catch (e) { $("loop").textContent = "loop: ?"; }
}

async function init() {
  const cfg = await api("GET", "/api/config");
  if (cfg.viser_port) $("viser").src = `${location.protocol}//${location.hostname}:${cfg.viser_port}/`;
  else $("view").querySelector("h2").textContent = "3D view (not started)";
  renderGains(await api("GET", "/api/params"));
  await Promise.all([refreshMissions(), refreshPresets(), refreshRecordings()]);
  connect();
  requestAnimationFrame(drawAll);
  setInterval(refreshStatus, 1000);
  setInterval(refreshRecordings, 5000);
}
init();
