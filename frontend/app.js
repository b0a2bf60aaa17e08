// Qball-X4 console: telemetry over the WebSocket, commands and parameters over REST. No build step.
"use strict";

const $ = (id) => document.getElementById(id);
const DEG = 180 / Math.PI;
const HISTORY_S = 30;                  // longest chart window
const buf = [];                        // telemetry frames of the last HISTORY_S seconds
const track = [];                      // the flight's ground track for the map (decimated)
let trackRecording = null;             // the recording whose ground track the map shows
const store = {                        // the console's choices survive a reload (localStorage)
  get: (k, d) => { try { const v = localStorage.getItem("qball." + k); return v === null ? d : JSON.parse(v); } catch (e) { return d; } },
  set: (k, v) => { try { localStorage.setItem("qball." + k, JSON.stringify(v)); } catch (e) { /* private mode */ } },
};
// the token and the lease are secrets of this browser tab: sessionStorage (gone when the tab closes)
let lease = sessionStorage.getItem("qball.lease") || "";
let cfg = {}, health = {}, overview = null, gainsInForce = null, gainsMeta = null;
let lastFrame = null, lastFrameAt = 0, currentRecording = null, lowBatteryTold = 0;
// a station of two or more vehicles: the one shown and commanded ("" with one), the others from /api/fleet
let vehicle = "", fleet = null, ws = null, closerTold = false;
const otherPlans = {};                 // vehicle -> [recording, plan path] for the map
const appliedAt = [];                  // vehicle times at which gains were applied (marked on the response chart)

// ---------------------------------------------------------------- REST helpers, plain-word messages
function headers(json = true) {
  const h = {};
  if (json) h["Content-Type"] = "application/json";
  const tok = $("token").value.trim();
  if (tok) h["Authorization"] = "Bearer " + tok;
  if (lease) h["X-Control-Lease"] = lease;
  const who = $("operator").value.trim();
  if (who) h["X-Operator"] = who.replace(/[^\w .@-]/g, "").slice(0, 64);     // the station's log names who did what
  return h;
}

function where(loc) {
  const parts = (loc || []).filter((p, i) => !(i === 0 && (p === "body" || p === "query" || p === "path")));
  return parts.reduce((s, p) => (typeof p === "number" ? `${s}[${p}]` : s ? `${s}.${p}` : String(p)), "");
}

function describeError(body, status) {
  const d = body && body.detail;
  if (status === 401) return "the operator token is missing: paste the token `qball serve` printed into Operator > Token";
  if (status === 403 && typeof d === "string" && d.includes("token")) return "the operator token is wrong: paste the token `qball serve` printed into Operator > Token";
  if (Array.isArray(d)) return d.map((e) => (where(e.loc) ? `${where(e.loc)}: ` : "") + e.msg).join("\n");
  if (typeof d === "string") return d;
  if (status === 413) return "the file is too large for the server";
  return d ? JSON.stringify(d) : `the server answered HTTP ${status}`;
}

// every REST call names the chosen vehicle (the server's get_state reads ?vehicle=; other routes ignore it)
function withVehicle(path, name = vehicle) {
  if (!name || !path.startsWith("/api/")) return path;
  const u = new URL(path, location.origin);
  u.searchParams.set("vehicle", name);
  return u.pathname + u.search;
}

async function api(method, path, body, opts = {}) {
  path = withVehicle(path, opts.vehicle ?? vehicle);
  const init = { method, headers: headers(!opts.raw) };
  if (body !== undefined) init.body = opts.raw ? body : JSON.stringify(body);
  if (opts.contentType) init.headers["Content-Type"] = opts.contentType;
  let r;
  try { r = await fetch(path, init); } catch (e) { throw new Error("the server does not answer (is qball serve running?)"); }
  let data = null;
  try { data = await r.json(); } catch (e) { /* empty body */ }
  if (!r.ok) { const err = new Error(describeError(data, r.status)); err.status = r.status; throw err; }
  return data;
}

// a recording's CSV or MCAP: the downloads need the operator token, which a plain link cannot send
async function download(a) {
  const status = "recordings-status";
  let r;
  try { r = await fetch(a.getAttribute("href"), { headers: headers(false) }); }
  catch (e) { say(status, "the server does not answer (is qball serve running?)", false); return; }
  if (!r.ok) {
    let data = null;
    try { data = await r.json(); } catch (e) { /* not JSON */ }
    say(status, "download: " + describeError(data, r.status), false);
    return;
  }
  const disp = r.headers.get("Content-Disposition") || "";
  const m = disp.match(/filename="?([^";]+)"?/);
  const url = URL.createObjectURL(await r.blob());
  const tmp = document.createElement("a");
  tmp.href = url;
  tmp.download = m ? m[1] : a.getAttribute("href").split("/").filter(Boolean).pop();
  document.body.appendChild(tmp);
  tmp.click();
  tmp.remove();
  setTimeout(() => URL.revokeObjectURL(url), 60000);
}

function say(id, text, ok = true) {
  const el = $(id);
  el.textContent = text;
  el.className = "msg " + (ok ? "ok" : "error");
}

// the message log: this console's own notes, and the station's log (every console's commands, with who
// sent them, and what the vehicles did), which the station keeps: a reloaded page gets it back
const MAX_MESSAGES = 200;
function log(text, level = "info", opts = {}) {
  const li = document.createElement("li");
  li.className = level;
  const t = opts.time ? new Date(opts.time) : new Date();
  li.innerHTML = `<time>${t.toTimeString().slice(0, 8)}</time>`;
  li.appendChild(document.createTextNode(text));
  if (opts.operator) { const w = document.createElement("span"); w.className = "who"; w.textContent = ` (${opts.operator})`; li.appendChild(w); }
  if (opts.seq) li.dataset.seq = opts.seq;
  const ol = $("messages");
  ol.prepend(li);
  while (ol.children.length > MAX_MESSAGES) ol.lastChild.remove();
}
let eventsSeen = 0, eventsBusy = false;
async function pollEvents() {
  if (eventsBusy) return;
  eventsBusy = true;
  try {
    const r = await api("GET", `/api/events?after=${eventsSeen}`, undefined, { vehicle: "" });
    for (const e of r.events) {
      eventsSeen = Math.max(eventsSeen, e.seq);
      log(e.text, e.level, { time: e.time, operator: e.operator, seq: e.seq });
    }
  } catch (e) { /* the health lights say the server is not answering */ }
  finally { eventsBusy = false; }
}

function pill(id, text, level) {
  const el = $(id);
  el.textContent = text;
  el.className = "pill " + (level || "");
}

// ---------------------------------------------------------------- telemetry
function connect() {
  const q = vehicle ? `?vehicle=${encodeURIComponent(vehicle)}` : "";
  ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws/telemetry${q}`);
  ws.onopen = () => pill("conn", "telemetry: live", "ok");
  ws.onclose = () => { pill("conn", "telemetry: lost, reconnecting", "bad"); setTimeout(connect, 1000); };
  ws.onmessage = (ev) => {
    const s = JSON.parse(ev.data);
    // a fresh vehicle (Arm): its clock starts again, and so do the charts and, for a recorded flight, the track
    if (buf.length && s.t < buf[buf.length - 1].t) buf.length = 0;
    if (track.length && s.recording && s.t < track[track.length - 1][2]) track.length = 0;
    // the ground track stays on the map after the flight ends; it starts again with the next flight's recording
    if (s.recording !== currentRecording) {
      if (s.recording) { if (trackRecording !== s.recording) track.length = 0; trackRecording = s.recording; }
      currentRecording = s.recording; refreshOverview();
    }
    buf.push(s);
    while (buf.length && s.t - buf[0].t > HISTORY_S) buf.shift();
    // what the vehicle has: its motion-capture pose, held where it was last tracked (truth only as an overlay)
    if (s.mocap_x != null) lastPose = { x: s.mocap_x, y: s.mocap_y, yaw: s.mocap_yaw };
    if (s.source !== chartSource) { chartSource = s.source; buildLiveCharts(); }
    if (!track.length || s.t - track[track.length - 1][2] >= 0.1) {
      if (s.recording || !trackRecording) track.push([s.mocap_x, s.mocap_y, s.t]);
      if (track.length > 6000) track.splice(0, track.length - 6000);
    }
    lastFrame = s; lastFrameAt = performance.now();
    showState(s);
    showInterlock(s);
    heartbeatIfDue();
  };
}

const STATE_WORDS = {
  initialize: "initialising", take_off: "taking off", go_to_waypoint: "flying to waypoint",
  hover_at_waypoint: "holding at waypoint", continuous_hover: "hovering", landing: "landing",
  landed: "landed", aborted: "aborted, motors off",
};
const LAND_WORDS = { throttle_down: "throttle down", land_command: "land command", mission_end: "mission ended",
  mocap_lost: "motion capture lost", link_timeout: "link timed out" };

function showState(s) {
  $("vehicle-kind").textContent = (vehicle ? `${vehicle}: ` : "vehicle: ") + (s.vehicle_kind === "sim" ? "simulator" : s.vehicle_kind) + (s.mission ? ` / ${s.mission}` : "");
  $("vehicle-kind").dataset.source = s.source || "";
  let words = STATE_WORDS[s.fsm_state_name] || s.fsm_state_name;
  const ovNow = overview && overview.mission === s.mission ? overview : null;
  const plan = ovNow && ovNow.plan;
  if (s.fsm_state_name === "continuous_hover" && plan && s.guidance === 1) words = "following the plan";
  if (!s.mission && ["initialize", "landed", "aborted"].includes(s.fsm_state_name)) words = s.fsm_state_name === "initialize" ? "idle, no mission armed" : words + ", disarmed";
  if (s.land_reason_name) words += ` (${LAND_WORDS[s.land_reason_name] || s.land_reason_name})`;
  const lvl = s.fsm_state_name === "aborted" ? "bad" : s.fsm_state_name === "landing" || s.land_reason_name === "mocap_lost" ? "warn" : "ok";
  pill("fsm", "state: " + words, lvl);
  $("fsm").dataset.state = s.fsm_state_name;
  // the guidance selector shows the source in force (unless the operator is choosing one right now)
  if (s.guidance != null && document.activeElement !== $("guidance")) $("guidance").value = String(s.guidance ? 1 : 0);
  $("wp").textContent = waypointWords(s, ovNow);
  $("wp").dataset.wp = s.wp_index;
  showBattery(s.battery_v);
  const link = s.link || {};
  const what = link.kind || (link.emulated ? "emulator" : link.emulated === false ? "Qball" : "");
  const cmds = link.commands || {};
  if (cmds.refusing) pill("link", `link: COMMANDS REFUSED (${cmds.last_refusal})`, "bad blink");
  else pill("link", "link: " + (link.connected ? "ok" : "LOST") + (what ? ` (${what})` : "") +
    (link.rx_rejected ? `, ${link.rx_rejected} rejected` : ""), link.connected ? (link.rx_rejected ? "warn" : "ok") : "bad blink");
  const mc = link.mocap || {}, gate = mc.gate || {};
  const via = mc.source === "natnet" ? " (Optitrack" + (mc.latency_s != null ? `, ${(1000 * mc.latency_s).toFixed(0)} ms` : "") + ")" : "";
  // which source feeds the pose, and what was refused (frames from another sender, implausible frames)
  const refused = (gate.rejected_total || 0) + (mc.rejected_source || 0);
  const why = Object.entries({ ...(gate.rejected || {}), ...(mc.rejected_source ? { "not Motive": mc.rejected_source } : {}) })
    .map(([k, n]) => `${k} ${n}`).join(", ");
  if (gate.diverged) pill("mocap", `mocap: NOT TRUSTED (${gate.diverged})`, "bad blink");
  else if (s.flag_mocap_lost) pill("mocap", "mocap: LOST" + (mc.problem ? ` (${mc.problem})` : ""), "bad blink");
  else if (s.mocap_x == null) pill("mocap", "mocap: no sample", "warn");
  else pill("mocap", "mocap: tracking" + via + (refused ? `, refused: ${why}` : ""),
    gate.rejected_recently || mc.source_rejected_recently ? "warn" : "ok");
  $("mocap").title = "motion capture (Optitrack)" + (mc.feeding ? `: ${mc.feeding}` : "") +
    (mc.last_rejected_source ? `; last foreign sender ${mc.last_rejected_source}` : "") +
    (gate.last_reject ? `; last refused ${gate.last_reject}` : "");
  showProgress(s);
}

// what the vehicle follows, in the status bar: a waypoint of the list, or the plan (an IDVD mission has no
// waypoint list: it hovers at its start, then follows its plan)
function waypointWords(s, ov) {
  if (!s.mission) return "no mission";
  if (!ov) return "waypoint: ?";
  if (ov.plan) {
    const p = ov.plan, tau = p.plan_time_s;
    if (!p.started || tau == null) return "plan: hover at the start first";
    return tau >= p.duration_s ? "plan: flown" : `plan: ${Math.round((100 * tau) / p.duration_s)} %`;
  }
  const n = ov.waypoints.length;
  return `waypoint ${s.wp_index ?? "?"} of ${n}`;
}

function showBattery(v) {
  const b = cfg.battery;
  if (v == null || !b) return pill("battery", "battery: ?", "");
  const pct = Math.max(0, Math.min(100, (100 * (v - b.empty_v)) / (b.full_v - b.empty_v)));
  const level = v <= b.critical_v ? "bad blink" : v <= b.warn_v ? "warn" : "ok";
  const advice = v <= b.critical_v ? " LAND NOW" : v <= b.warn_v ? " low" : "";
  pill("battery", `battery: ${v.toFixed(2)} V, ${pct.toFixed(0)} %${advice}`, level);
  const stage = v <= b.critical_v ? 2 : v <= b.warn_v ? 1 : 0;
  if (stage > lowBatteryTold) {
    log(stage === 2 ? `Battery critical: ${v.toFixed(2)} V (${pct.toFixed(0)} %): land now.`
                    : `Battery low: ${v.toFixed(2)} V (${pct.toFixed(0)} %): plan the landing.`, stage === 2 ? "error" : "warn");
  }
  lowBatteryTold = stage;
}

function showProgress(s) {
  const text = $("progress-text"), bar = $("progress-bar");
  const ov = overview;
  if (!s.mission || !ov || ov.mission !== s.mission) { text.textContent = s.mission ? `mission ${s.mission}` : "no mission armed"; bar.style.width = "0"; return; }
  if (ov.plan) {
    const p = ov.plan;
    const tau = p.plan_time_s;
    if (!p.started || tau == null) {
      text.textContent = `${s.mission}: planned (${p.duration_s.toFixed(1)} s); take off, hover at the start, then the plan runs`;
      bar.style.width = "0";
    } else {
      const arrived = tau >= p.duration_s;
      const pct = Math.round((100 * tau) / p.duration_s);
      const how = s.guidance === 1 ? "following the plan" : "plan running (guidance: waypoint state machine)";
      text.textContent = arrived ? `${s.mission}: plan flown, arrived at ${p.duration_s.toFixed(1)} s` +
        (p.desired_time_s ? ` (desired ${p.desired_time_s} s)` : "") :
        `${s.mission}: ${how}: ${pct} % · plan time ${tau.toFixed(1)} s of ${p.duration_s.toFixed(1)} s, arrival in ${(p.duration_s - tau).toFixed(1)} s` +
        (p.desired_time_s ? ` (desired ${p.desired_time_s} s)` : "") + (p.replans ? `, ${p.replans} re-plan(s)` : "");
      bar.style.width = `${Math.min(100, (100 * tau) / p.duration_s)}%`;
    }
    return;
  }
  const n = ov.waypoints.length, i = s.wp_index ?? 0;
  const st = STATE_WORDS[s.fsm_state_name] || s.fsm_state_name;
  const done = ["continuous_hover", "landing", "landed"].includes(s.fsm_state_name) && i >= n - 1;
  text.textContent = `${s.mission}: waypoint ${i} of ${n} (0 to ${n - 1}), ${done ? "mission done, " : ""}${st}`;
  bar.style.width = `${n ? (100 * (done ? n : i)) / n : 0}%`;
}

// a reloaded page: the charts, the ground track and the log from the station's memory
async function restoreHistory() {
  let r;
  try { r = await api("GET", "/api/telemetry/recent?seconds=300"); } catch (e) { return; }
  const n = r.t.length;
  const rows = Array.from({ length: n }, (_, i) => { const f = {}; for (const k in r) if (Array.isArray(r[k])) f[k] = r[k][i]; return f; });
  // the charts: the latest vehicle clock's last HISTORY_S seconds
  let k = n - 1;
  while (k > 0 && rows[k - 1].t <= rows[k].t && rows[n - 1].t - rows[k - 1].t <= HISTORY_S) k--;
  buf.length = 0;
  for (const f of rows.slice(k)) buf.push(f);
  // the ground track: the latest recording's
  const last = [...rows].reverse().find((f) => f.recording);
  track.length = 0;
  if (last) {
    trackRecording = last.recording;
    for (const f of rows) if (f.recording === last.recording && f.mocap_x != null) track.push([f.mocap_x, f.mocap_y, f.t]);
  }
  if (n) { const f = rows[n - 1]; if (f.mocap_x != null) lastPose = { x: f.mocap_x, y: f.mocap_y, yaw: f.mocap_yaw }; }
}

async function refreshOverview() {
  try { overview = await api("GET", "/api/mission/overview"); } catch (e) { /* shown by the status pill */ }
}

// ---------------------------------------------------------------- charts
const C = { x: "#1565c0", y: "#c62828", z: "#2e7d32", k: "#222", p: "#6a1b9a", o: "#9e9d24" };
const num = (v, k = 1) => (v == null ? null : v * k);
let chartSource = null, lastPose = null;   // "sim" | "link" (telemetry source); the last tracked pose
// the simulator's truth, drawn thin and grey beside the measurement, only when the vehicle is simulated
const truth = (label, get) => (chartSource === "sim" ? [{ label: label + " true (sim)", color: "#9e9e9e", width: 0.8, get }] : []);
// the motors of the vehicle shown, from its vehicle file (GET /api/config `motors`): each rotor's telemetry column
// and label in the file's rotor order, and the command unit
const ROTOR_COLORS = [C.k, C.y, C.x, C.z, C.p, C.o, "#00838f", "#ef6c00"];
function vehicleMotors() {
  const all = cfg.motors || {};
  return all[vehicle] || Object.values(all)[0] || null;
}
// a recording's motors: its own pwm columns, labelled as the vehicle shown when it is the same airframe
function recordingMotors(series, meta) {
  const cols = Object.keys(series).filter((k) => /^pwm\d+$/.test(k)).sort((a, b) => +a.slice(3) - +b.slice(3));
  const m = vehicleMotors();
  const same = m && meta && meta.vehicle === m.airframe && m.rotors.length === cols.length;
  return { unit: same ? m.unit : "command", rotors: cols.map((c, k) => ({ column: c, label: same ? m.rotors[k].label : `rotor ${k + 1}` })) };
}
function liveSeries(motors = vehicleMotors()) {
  const rotors = motors ? motors.rotors : [];
  return [
    { title: "Position", unit: "m", series: [
      { label: "x North", color: C.x, get: (f) => f.mocap_x }, { label: "x cmd", color: C.x, dash: true, get: (f) => f.cmd_x },
      { label: "y West", color: C.y, get: (f) => f.mocap_y }, { label: "y cmd", color: C.y, dash: true, get: (f) => f.cmd_y },
      ...truth("x", (f) => f.true_x), ...truth("y", (f) => f.true_y)] },
    { title: "Height", unit: "m", series: [
      { label: "mocap", color: C.z, get: (f) => f.mocap_z }, { label: "sonar", color: C.o, get: (f) => f.sonar },
      { label: "cmd", color: C.k, dash: true, get: (f) => f.cmd_z_sigmoid ?? f.cmd_z }, ...truth("z", (f) => f.true_z)] },
    { title: "Attitude", unit: "deg", minSpan: 2, series: [
      { label: "roll (est.)", color: C.x, get: (f) => num(f.est_roll, DEG) }, { label: "roll cmd", color: C.x, dash: true, get: (f) => num(f.cmd_roll, DEG) },
      { label: "pitch (est.)", color: C.y, get: (f) => num(f.est_pitch, DEG) }, { label: "pitch cmd", color: C.y, dash: true, get: (f) => num(f.cmd_pitch, DEG) },
      ...truth("roll", (f) => num(f.true_roll, DEG)), ...truth("pitch", (f) => num(f.true_pitch, DEG))] },
    { title: "Heading", unit: "deg", minSpan: 2, series: [
      { label: "yaw (mocap)", color: C.p, get: (f) => num(f.mocap_yaw, DEG) }, { label: "cmd", color: C.p, dash: true, get: (f) => num(f.cmd_yaw, DEG) },
      ...truth("yaw", (f) => num(f.true_yaw, DEG))] },
    { title: "Motor commands", unit: motors ? motors.unit : "command", minSpan: 0.005, series: rotors.map((r, i) => ({
      label: r.label, color: ROTOR_COLORS[i % ROTOR_COLORS.length], get: (f) => f[r.column] })) },
    { title: "Battery", unit: "V", minSpan: 0.2, series: [{ label: "voltage", color: C.o, get: (f) => f.battery_v }] },
  ];
}
let liveCharts = [], responseCharts = {};

function buildLiveCharts() {
  const box = $("live-charts");
  box.innerHTML = "";
  liveCharts = liveSeries().map((o) => new QChart.TimeChart(box, o));
  const resp = $("response-chart");
  resp.innerHTML = "";
  const all = liveSeries();
  responseCharts = { position: new QChart.TimeChart(resp, { ...all[0], id: "response-position" }),
    height: new QChart.TimeChart(resp, { ...all[1], id: "response-height" }),
    attitude: new QChart.TimeChart(resp, { ...all[2], id: "response-attitude" }),
    heading: new QChart.TimeChart(resp, { ...all[3], id: "response-heading" }) };
  showResponse();
}

function showResponse() {
  const sel = $("response-loop").value;
  for (const [k, ch] of Object.entries(responseCharts)) ch.el.style.display = k === sel ? "" : "none";
}

function activeTab() { return document.querySelector(".tab.active")?.id?.slice(4); }

function drawAll() {
  const t1 = buf.length ? buf[buf.length - 1].t : 0;
  const win = Number($("chart-window").value) || 20;
  const tab = activeTab();
  if (tab === "telemetry") for (const ch of liveCharts) ch.draw(buf, t1 - win, t1);
  if (tab === "gains") {
    const ch = responseCharts[$("response-loop").value];
    if (ch) { ch.markers = appliedAt; ch.draw(buf, t1 - win, t1); }
  }
  const s = lastFrame || {};
  QChart.drawAttitude($("adi"), s.est_roll, s.est_pitch, lastPose ? lastPose.yaw : null);
  QChart.drawMap($("map"), mapScene(s));
  if (lastFrameAt && performance.now() - lastFrameAt > 1000 * ((cfg.telemetry && cfg.telemetry.stale_s) || 2) && $("conn").classList.contains("ok")) {
    pill("conn", "telemetry: stalled", "bad");
  }
  requestAnimationFrame(drawAll);
}

function mapBounds() {
  const lb = cfg.lab_bounds_m || { x: [-3, 3], y: [-2, 2] };
  return { x: lb.x, y: lb.y };
}

// what the map draws of the armed mission: the layers its kind names (GET /api/mission-kinds, the overview's
// `view`): waypoints, plan, obstacles, and a circle (drawn as the plan's dashed line until a plan exists)
function missionLayers(ov) {
  if (!ov) return { waypoints: [], plan: null, obstacles: [] };
  const draws = (ov.view && ov.view.draws) || (missionKinds[ov.kind] || {}).draws || ["waypoints", "plan", "obstacles"];
  const c = ov.shapes && ov.shapes.circle;
  const circle = draws.includes("circle") && c ? Array.from({ length: 73 }, (_, i) => [
    c.center_m[0] + c.radius_m * Math.cos((i * Math.PI) / 36), c.center_m[1] + c.radius_m * Math.sin((i * Math.PI) / 36)]) : null;
  return { waypoints: draws.includes("waypoints") ? ov.waypoints : [], obstacles: draws.includes("obstacles") ? ov.obstacles : [],
    plan: draws.includes("plan") && ov.plan ? ov.plan.path : circle };
}

function mapScene(s) {
  const ov = overview && s.mission && overview.mission === s.mission ? overview : null;
  const layers = missionLayers(ov);
  return { bounds: mapBounds(), zone: cfg.zone, obstacles: layers.obstacles, waypoints: layers.waypoints,
    plan: layers.plan, track, activeWp: s.wp_index, others: otherVehicles(),
    vehicle: { ...(lastPose || { x: null, y: null, yaw: null }), name: vehicle },
    cmd: { x: s.cmd_x, y: s.cmd_y } };
}

function mapLegend() {
  $("map-legend").innerHTML = [["#111", "solid", "ground track"], ["#1565c0", "solid", "waypoints"], ["#6a1b9a", "dashed", "plan"],
    ["#2e7d32", "dashed", "flyable zone"], ["#b71c1c", "solid", "obstacle"], ["#d50000", "solid", "vehicle"], ["#ef6c00", "solid", "command"],
    ...(document.body.classList.contains("fleet") ? [["#455a64", "solid", "other vehicles"], ["#90a4ae", "dashed", "their plans"]] : [])]
    .map(([c, st, l]) => `<span class="key"><i style="border-color:${c};border-style:${st}"></i>${l}</span>`).join("");
}

// ---------------------------------------------------------------- operator, missions, commands
function armWords(r) {
  const several = r.vehicles && Object.keys(r.vehicles).length > 1;
  const arrival = r.plan ? `${r.plan.arrival_time_s?.toFixed?.(1) ?? "?"} s to arrival` : "";
  if (several) {
    const who = Object.entries(r.vehicles).map(([n, v]) => `${n} (${v.plan})`).join(" and ");
    return `Armed ${r.armed} on ${who}: plans ready, ${arrival}. Recording to ${Object.values(r.vehicles).map((v) => v.recording).join(", ")}. ` +
      "Next: Take off each vehicle; their plans start together once all of them hover at their starts.";
  }
  return `Armed ${r.armed}` + (r.plan ? `: plan ready, ${arrival}, ${r.plan.min_clearance_m?.toFixed?.(2) ?? "?"} m to spare beyond the safe zone` : "") +
    `. Recording to ${r.recording}. Next: Take off.`;
}

const COMMAND_WORDS = {
  arm: armWords,
  takeoff: (r) => `Taking off: throttle stick at ${Math.round(100 * r.throttle)} %; the state machine initialises for 3 s, then climbs.`,
  land: (r) => (r.note ? `Land: ${r.note}.` : r.disarmed ? `On the ground: disarmed${r.recording ? `, recording ${r.recording} closed` : ""}.` : "Landing at the current position."),
  abort: (r) => (r.note ? `Abort: ${r.note}.` : "Abort: motors stopped."),
  disarm: (r) => `Disarmed${r.recording ? `: recording ${r.recording} closed` : ""}; Arm a mission to fly again.`,
  guidance: (r) => `Guidance: ${r.guidance ? "planned trajectory" : "waypoint state machine"}.`,
};

const SENDING_WORDS = { land: "Land", abort: "Abort", disarm: "Disarm", takeoff: "Take off", arm: "Arm", guidance: "Guidance" };
async function command(name, body) {
  // said at once, whatever the server's load: the operator sees the click taken while the answer comes
  const sent = (vehicle ? `${vehicle}: ` : "") + `${SENDING_WORDS[name] || name}: sent, waiting for the station...`;
  if (name !== "arm") say("command-status", sent);
  try {
    const r = await api("POST", "/api/vehicle/" + name, body);
    const text = (vehicle ? `${vehicle}: ` : "") + (COMMAND_WORDS[name] || ((x) => `${name}: done`))(r || {});
    say("command-status", text);
    pollEvents();               // the station's log has it now, with who sent it: every console shows it
    return r;
  } catch (e) {
    const text = `${vehicle ? vehicle + ": " : ""}${name} refused: ${e.message}`;
    say("command-status", text, false);
    log(text, "error");
  }
}

// the mission kinds the station flies, by name: title, what the map draws (draws), how it flies, .plan or not
let missionKinds = {};
async function refreshMissionKinds() {
  try { missionKinds = Object.fromEntries((await api("GET", "/api/mission-kinds")).map((k) => [k.name, k])); } catch (e) { /* the list still shows */ }
}

async function refreshMissions() {
  const list = await api("GET", "/api/missions");
  const sel = $("mission-list");
  const keep = sel.value || store.get("mission", "");
  sel.innerHTML = "";
  for (const m of list) {
    const o = document.createElement("option");
    o.value = m.name; o.textContent = `${m.name} (${m.label || (missionKinds[m.kind] || {}).title || m.kind})`;
    sel.appendChild(o);
  }
  if (keep && list.some((m) => m.name === keep)) sel.value = keep;
  updatePlanLink();
}

function updatePlanLink() {
  const name = $("mission-list").value;
  const a = $("plan-export");
  a.href = name ? `/api/missions/${encodeURIComponent(name)}/plan?frame=${$("plan-frame").value}` : "#";
  a.setAttribute("download", `${name}.plan`);
  a.textContent = name ? `download ${name}.plan` : "download .plan";
}

$("token").oninput = () => sessionStorage.setItem("qball.token", $("token").value.trim());
$("operator").oninput = () => store.set("operator", $("operator").value);
$("mission-list").onchange = () => { store.set("mission", $("mission-list").value); updatePlanLink(); };
$("plan-frame").onchange = () => { store.set("planFrame", $("plan-frame").value); updatePlanLink(); };

$("acquire").onclick = async () => {
  try {
    const r = await api("POST", "/api/control/acquire", { operator: $("operator").value || "operator" });
    lease = r.lease; sessionStorage.setItem("qball.lease", lease);
    say("control-status", `control held by ${r.operator} (kept alive while this page is open; closing it gives control back)`);
    leaseBanner(null);
    pollEvents();
  } catch (e) { say("control-status", e.message, false); log("Take control refused: " + e.message, "error"); }
};
$("release").onclick = async () => {
  if (!lease) return say("control-status", "this page does not hold control", false);
  try {
    const r = await api("POST", "/api/control/release");
    lease = ""; sessionStorage.removeItem("qball.lease");
    say("control-status", r.released ? "control released: another operator may take it" : "control had already lapsed or been taken");
    pollEvents();
  } catch (e) { say("control-status", e.message, false); }
};
// a page that closes (or reloads) gives control back at once: sendBeacon is the one request a closing page
// still gets out; it sends no headers, so its body carries the token and the lease (POST /api/control/release-beacon)
window.addEventListener("pagehide", () => {
  const tok = $("token").value.trim();
  if (lease && tok && navigator.sendBeacon) navigator.sendBeacon("/api/control/release-beacon", JSON.stringify({ token: tok, lease }));
});
// a reloaded page (or a new tab with the token entered) takes control back when nobody else took it meanwhile
async function retakeControl() {
  try {
    const r = await api("POST", "/api/control/acquire", { operator: $("operator").value || "operator" });
    lease = r.lease; sessionStorage.setItem("qball.lease", lease);
    say("control-status", `control held by ${r.operator} again (this page had it before the reload)`);
  } catch (e) {
    lease = ""; sessionStorage.removeItem("qball.lease");
    say("control-status", "control not taken back: " + e.message, false);
  }
}
$("arm").onclick = async () => {
  const name = $("mission-list").value;
  if (!name) return say("command-status", "choose a mission first", false);
  say("command-status", `arming ${name}...`);
  const r = await command("arm", { mission: name });
  if (r) { await refreshOverview(); refreshRecordings(); }
};
$("takeoff").onclick = () => command("takeoff");
$("disarm").onclick = () => command("disarm");
// Land and Abort need only the token (never refused for want of the lease); Abort asks first.
function land() { closeAbort(); return command("land"); }
function askAbort() { const d = $("abort-confirm"); if (!d.open) { d.showModal(); $("abort-yes").focus(); } }
function closeAbort() { const d = $("abort-confirm"); if (d.open) d.close(); }
$("land").onclick = land;
$("abort").onclick = askAbort;
$("abort-yes").onclick = () => { closeAbort(); command("abort"); };
$("abort-land").onclick = land;
$("abort-no").onclick = closeAbort;
document.addEventListener("keydown", (ev) => {
  if (ev.ctrlKey || ev.metaKey || ev.altKey || ev.repeat) return;
  const dialogOpen = $("abort-confirm").open;
  const typing = !dialogOpen && ev.target && ev.target.closest && ev.target.closest("input, textarea, select, [contenteditable]");
  if (typing) return;
  const k = ev.key.toLowerCase();
  if (k === "l") { ev.preventDefault(); land(); }
  else if (k === "a" && !dialogOpen) { ev.preventDefault(); askAbort(); }
  else if (dialogOpen && ev.key === "Enter") { ev.preventDefault(); $("abort-yes").click(); }
});
$("guidance").onchange = async () => {
  const r = await command("guidance", { source: Number($("guidance").value) });
  if (!r) $("guidance").value = String((lastFrame && lastFrame.guidance) || 0);    // refused: show what flies
};

$("upload").onclick = async () => {
  const text = $("mission-text").value;
  const isJson = text.trim().startsWith("{");
  try {
    const r = await api("POST", "/api/missions", text, { raw: true, contentType: isJson ? "application/json" : "application/yaml" });
    say("upload-status", `stored ${r.stored}`);
    log(`Mission ${r.stored} stored; it is selected for Arm.`);
    await refreshMissions();
    $("mission-list").value = r.stored; store.set("mission", r.stored); updatePlanLink();
  } catch (e) { say("upload-status", "mission refused:\n" + e.message, false); }
};
$("edit-selected").onclick = async () => {
  const name = $("mission-list").value;
  try {
    const doc = await api("GET", `/api/missions/${encodeURIComponent(name)}`);
    $("mission-text").value = JSON.stringify(doc, null, 2);
    say("upload-status", `${name} loaded into the editor (as JSON); change the name to keep the original`);
  } catch (e) { say("upload-status", e.message, false); }
};
$("plan-import").onclick = async () => {
  const f = $("plan-file").files[0];
  if (!f) return say("plan-status", "choose a .plan file first", false);
  const name = ($("plan-name").value.trim() || f.name.replace(/\.(plan|json)$/i, "")).replace(/[^A-Za-z0-9_.-]+/g, "_");
  try {
    const r = await api("POST", `/api/missions/import-plan?name=${encodeURIComponent(name)}`, await f.text(), { raw: true, contentType: "application/json" });
    const ends = r.land_at_end === true ? "lands at the end" : r.land_at_end === false ? "hovers at the end until you land it"
      : "ends as the station's settings say";
    const dropped = (r.dropped || []).length ? `\ndropped, not flown:\n${r.dropped.join("\n")}` : "";
    say("plan-status", `imported ${f.name} as mission ${r.stored} (${r.label || r.waypoints + " waypoints"}, ${ends})${dropped}`);
    log(`Plan ${f.name} imported as ${r.stored}${(r.dropped || []).length ? `, ${r.dropped.length} item(s) dropped` : ""}.`);
    await refreshMissions();
    $("mission-list").value = r.stored; store.set("mission", r.stored); updatePlanLink();
  } catch (e) { say("plan-status", `${f.name} refused: ${e.message}`, false); }
};

// ---------------------------------------------------------------- gains: grouped by loop, units, bounds, sliders
function getPath(obj, path) { return path.split(".").reduce((o, k) => (o == null ? o : o[k]), obj); }
function setPath(obj, path, value) {
  const keys = path.split(".");
  let o = obj;
  for (const k of keys.slice(0, -1)) o = o[k] = o[k] || {};
  o[keys[keys.length - 1]] = value;
}
function boundsText(f) {
  const parts = [];
  if (f.min != null) parts.push(`${f.min_exclusive ? ">" : "≥"} ${f.min}`);
  if (f.max != null) parts.push(`${f.max_exclusive ? "<" : "≤"} ${f.max}`);
  return parts.join(", ");
}
function outOfBounds(f, v) {
  if (!isFinite(v)) return "not a number";
  if (f.min != null && (f.min_exclusive ? v <= f.min : v < f.min)) return `must be ${f.min_exclusive ? ">" : "≥"} ${f.min}`;
  if (f.max != null && (f.max_exclusive ? v >= f.max : v > f.max)) return `must be ${f.max_exclusive ? "<" : "≤"} ${f.max}`;
  return "";
}

function numberRow(f, name, value, label) {
  const row = document.createElement("div");
  row.className = "gain";
  const [lo, hi] = f.slider;
  const step = (hi - lo) / 500 || 0.001;
  row.innerHTML = `<span class="name" title="${f.description || f.path}">${label}</span>` +
    `<input type="range" min="${lo}" max="${Math.max(hi, value)}" step="${step}" value="${value}" aria-label="${name} slider">` +
    `<input type="number" step="any" name="${name}" value="${value}" data-kind="${f.kind}" aria-label="${name}">` +
    `<span class="bounds">${f.unit}${boundsText(f) ? " · " + boundsText(f) : ""}</span>`;
  const [range, box] = row.querySelectorAll("input");
  range.oninput = () => { box.value = Number(range.value).toPrecision(4).replace(/\.?0+$/, ""); gainsEdited(); };
  box.oninput = () => { if (isFinite(Number(box.value))) range.value = box.value; gainsEdited(); };
  return row;
}

function renderGains(g) {
  gainsInForce = g;
  const form = $("gains");
  form.innerHTML = "";
  if (!gainsMeta) return;
  const open = store.get("gainsOpen", ["limits", "height", "position"]);
  const groups = [...gainsMeta.groups].sort((a, b) => b.key.length - a.key.length);   // longest prefix wins
  const byGroup = new Map(gainsMeta.groups.map((gr) => [gr.key, []]));
  for (const f of gainsMeta.fields) {
    const gr = groups.find((x) => x.key === "" || f.path === x.key || f.path.startsWith(x.key + "."));
    byGroup.get(gr.key).push(f);
  }
  for (const gr of gainsMeta.groups) {
    const fields = byGroup.get(gr.key);
    if (!fields.length) continue;
    const det = document.createElement("details");
    det.dataset.group = gr.key;
    det.open = open.includes(gr.key);
    det.innerHTML = `<summary>${gr.title}<span class="unit">${gr.loop}</span></summary>`;
    det.ontoggle = () => {
      const now = [...form.querySelectorAll("details")].filter((d) => d.open).map((d) => d.dataset.group);
      store.set("gainsOpen", now);
      const loop = { height: "height", position: "position", cascade: "position", inner_lqr: "attitude", heading: "heading" }[gr.key];
      if (det.open && loop) { $("response-loop").value = loop; store.set("responseLoop", loop); showResponse(); }
    };
    for (const f of fields) {
      const leaf = gr.key ? f.path.slice(gr.key.length + 1) : f.path;
      const v = getPath(g, f.path);
      if (f.kind === "number" || f.kind === "int") det.appendChild(numberRow(f, f.path, v, leaf));
      else if (f.kind === "list") {
        const row = document.createElement("div");
        row.className = "gain";
        row.innerHTML = `<span class="name">${leaf}</span><span></span><span></span><span class="bounds">${f.unit}</span>`;
        det.appendChild(row);
        v.forEach((x, i) => det.appendChild(numberRow({ ...f, min: f.item_min, max: null }, `${f.path}.${i}`, x, `${leaf}[${i}]`)));
      } else if (f.kind === "bool") {
        const row = document.createElement("div");
        row.className = "gain";
        row.innerHTML = `<span class="name">${leaf}</span><label class="inline"><input type="checkbox" name="${f.path}" data-kind="bool" ${v ? "checked" : ""}> on</label>`;
        row.querySelector("input").onchange = gainsEdited;
        det.appendChild(row);
      } else {
        const row = document.createElement("div");
        row.className = "gain";
        const opts = (f.enum || [v]).map((o) => `<option ${o === v ? "selected" : ""}>${o}</option>`).join("");
        row.innerHTML = `<span class="name">${leaf}</span><select name="${f.path}" data-kind="enum">${opts}</select>`;
        row.querySelector("select").onchange = gainsEdited;
        det.appendChild(row);
      }
    }
    form.appendChild(det);
  }
  // a link vehicle's onboard gains (its layout does not carry them): shown, not editable here
  const onboard = new Set(gainsMeta.fields.filter((f) => !f.editable).map((f) => f.path));
  for (const el of form.querySelectorAll("[name]")) {
    if (!onboard.has(el.name.replace(/\.\d+$/, ""))) continue;
    const row = el.closest(".gain");
    for (const input of row.querySelectorAll("input, select")) input.disabled = true;
    row.classList.add("onboard");
    row.title = "onboard: the vehicle's own gain, not carried by the link layout";
  }
  if (gainsMeta.note) form.insertAdjacentHTML("afterbegin", `<p class="note" id="gains-note">${gainsMeta.note}</p>`);
  gainsEdited();
}

function fieldMeta(name) {
  const path = name.replace(/\.\d+$/, "");
  return gainsMeta.fields.find((f) => f.path === path);
}

function changedGains() {
  const patch = {}, invalid = [];
  const lists = {};
  for (const el of $("gains").querySelectorAll("[name]")) {
    const kind = el.dataset.kind;
    const row = el.closest(".gain");
    let v;
    if (kind === "bool") v = el.checked;
    else if (kind === "enum") v = el.value;
    else {
      v = el.value.trim() === "" ? NaN : Number(el.value);
      const f = fieldMeta(el.name);
      const bad = f ? outOfBounds(/\.\d+$/.test(el.name) ? { ...f, min: f.item_min, max: null } : f, v) : "";
      row.classList.toggle("invalid", !!bad);
      if (bad) invalid.push(`${el.name} ${bad}`);
      if (!isFinite(v)) v = el.value;   // the server names the field and the rule
    }
    const m = /^(.*)\.(\d+)$/.exec(el.name);
    if (m && Array.isArray(getPath(gainsInForce, m[1]))) {
      (lists[m[1]] = lists[m[1]] || [...getPath(gainsInForce, m[1])])[Number(m[2])] = v;
      row.classList.toggle("changed", v !== getPath(gainsInForce, m[1])[Number(m[2])]);
      continue;
    }
    const old = getPath(gainsInForce, el.name);
    const changed = JSON.stringify(v) !== JSON.stringify(old);
    row.classList.toggle("changed", changed);
    if (changed) setPath(patch, el.name, v);
  }
  for (const [path, arr] of Object.entries(lists)) if (JSON.stringify(arr) !== JSON.stringify(getPath(gainsInForce, path))) setPath(patch, path, arr);
  return { patch, invalid };
}

function countLeaves(o) { return Object.values(o).reduce((n, v) => n + (v && typeof v === "object" && !Array.isArray(v) ? countLeaves(v) : 1), 0); }

function gainsEdited() {
  const { patch, invalid } = changedGains();
  const n = countLeaves(patch);
  const el = $("gains-changes");
  el.textContent = n ? `${n} change${n > 1 ? "s" : ""} not applied yet` + (invalid.length ? ` (out of bounds: ${invalid.join("; ")})` : "") : "no changes";
  el.className = n ? "dirty" : "";
}

$("apply-gains").onclick = async () => {
  const { patch } = changedGains();
  if (!Object.keys(patch).length) return say("gains-status", "nothing changed");
  try {
    renderGains(await api("PATCH", "/api/params", patch));
    if (buf.length) appliedAt.push(buf[buf.length - 1].t);
    const what = flatten(patch).map(([k, v]) => `${k} = ${v}`).join(", ");
    say("gains-status", "applied, in force now: " + what);
    pollEvents();
  } catch (e) {
    say("gains-status", "rejected, the old gains stay in force:\n" + e.message, false);
  }
};
function flatten(o, p = "") {
  return Object.entries(o).flatMap(([k, v]) => (v && typeof v === "object" && !Array.isArray(v) ? flatten(v, p + k + ".") : [[p + k, Array.isArray(v) ? `[${v}]` : v]]));
}
$("revert-gains").onclick = () => { renderGains(gainsInForce); say("gains-status", "edits discarded: the gains in force are shown"); };
$("save-preset").onclick = async () => {
  try { await api("POST", "/api/params/presets/" + encodeURIComponent($("preset-name").value)); refreshPresets(); say("gains-status", "preset saved"); }
  catch (e) { say("gains-status", e.message, false); }
};
$("load-preset").onclick = async () => {
  try { renderGains(await api("POST", `/api/params/presets/${encodeURIComponent($("preset-list").value)}/load`)); say("gains-status", "preset loaded and in force"); }
  catch (e) { say("gains-status", e.message, false); }
};
async function refreshPresets() {
  const sel = $("preset-list");
  sel.innerHTML = "";
  for (const n of await api("GET", "/api/params/presets")) sel.add(new Option(n, n));
}
$("response-loop").onchange = () => { store.set("responseLoop", $("response-loop").value); showResponse(); };

// ---------------------------------------------------------------- recordings browser
function fmtBytes(n) { return n > 1e6 ? `${(n / 1e6).toFixed(1)} MB` : `${Math.max(1, Math.round(n / 1e3))} kB`; }

async function refreshRecordings() {
  const body = $("recordings");
  let list;
  try { list = await api("GET", "/api/recordings"); } catch (e) { return; }
  const sel = store.get("recording", "");
  body.innerHTML = "";
  for (const r of list) {
    const tr = document.createElement("tr");
    tr.dataset.name = r.name;
    if (r.name === sel) tr.className = "selected";
    const enc = encodeURIComponent(r.name);
    tr.innerHTML = `<td><span class="name">${r.name}</span>${r.recording_now ? ' <span class="badge">recording</span>' : ""}</td>` +
      `<td>${fmtBytes(r.bytes)}${r.compressed ? " gz" : ""}</td>` +
      `<td><a href="/api/recordings/${enc}" download>CSV</a> · <a href="/api/recordings/${enc}/mcap" download>MCAP</a></td>`;
    for (const a of tr.querySelectorAll("a[download]")) a.onclick = (ev) => { ev.preventDefault(); download(a); };
    if (!r.recording_now) {
      tr.querySelector(".name").onclick = () => showRecording(r.name);
      const b = document.createElement("button");
      b.textContent = "diagnose";
      b.onclick = () => diagnoseStored(r.name);
      tr.lastChild.appendChild(b);
      if (window.QTune) QTune.decorateRow(tr, r.name);      // frontend/tune.js
    }
    body.appendChild(tr);
  }
}

async function showRecording(name) {
  store.set("recording", name);
  for (const tr of $("recordings").children) tr.classList.toggle("selected", tr.dataset.name === name);
  const box = $("rec-detail");
  box.innerHTML = `<p class="hint">loading ${name}...</p>`;
  let d;
  try { d = await api("GET", `/api/recordings/${encodeURIComponent(name)}/plot`); }
  catch (e) { box.innerHTML = ""; const p = document.createElement("p"); p.className = "msg error"; p.textContent = `${name}: ${e.message}`; box.appendChild(p); return; }
  const s = d.series, n = s.t.length;
  const frames = Array.from({ length: n }, (_, i) => { const f = {}; for (const k in s) f[k] = s[k][i]; return f; });
  const sm = d.summary, m = d.meta;
  const items = [`mission ${m.mission || "?"}`, `${sm.duration_s.toFixed(1)} s`, `${sm.samples} samples`,
    sm.max_height_m != null ? `max height ${sm.max_height_m.toFixed(2)} m` : null,
    sm.battery_start_v != null ? `battery ${sm.battery_start_v.toFixed(2)} → ${sm.battery_end_v.toFixed(2)} V` : null,
    sm.mocap_lost_fraction ? `mocap lost ${(100 * sm.mocap_lost_fraction).toFixed(1)} %` : null,
    m.controller ? `controller ${m.controller}` : null, m.started ? `started ${m.started}` : null].filter(Boolean);
  box.innerHTML = `<h3 id="rec-title">${d.name}</h3><div class="rec-summary">${items.map((x) => `<span>${x}</span>`).join("")}</div>` +
    `<div class="rec-plots"><div><canvas id="rec-map" class="square" aria-label="ground track"></canvas></div><div id="rec-charts"></div></div>`;
  const charts = liveSeries(recordingMotors(s, m)).map((o) => new QChart.TimeChart($("rec-charts"), o));
  const t0 = n ? frames[0].t : 0, t1 = n ? frames[n - 1].t : 1;
  const draw = () => {
    for (const ch of charts) ch.draw(frames, t0, t1 > t0 ? t1 : t0 + 1);
    QChart.drawMap($("rec-map"), { bounds: mapBounds(), zone: cfg.zone, track: frames.map((f) => [f.mocap_x ?? f.true_x, f.mocap_y ?? f.true_y]) });
  };
  requestAnimationFrame(draw);
  new ResizeObserver(() => requestAnimationFrame(draw)).observe($("rec-charts"));
  if (window.QTune) QTune.showRecording(name, d);        // frontend/tune.js
}

// ---------------------------------------------------------------- diagnosis: one panel per job
const jobPanels = new Map();

function jobPanel(job) {
  let el = jobPanels.get(job.job);
  if (!el) {
    el = document.createElement("div");
    el.className = "job";
    el.dataset.job = job.job;
    el.innerHTML = `<h3></h3><div class="bar"><div></div></div><div class="state"></div><div class="result"></div>`;
    $("diag-jobs").prepend(el);
    jobPanels.set(job.job, el);
  }
  return el;
}

function showJob(s) {
  const el = jobPanel(s);
  el.className = "job " + s.status;
  el.dataset.status = s.status;
  el.querySelector("h3").textContent = `${s.recording} (${s.source === "upload" ? "uploaded file" : "stored flight"})`;
  el.querySelector(".bar > div").style.width = `${Math.round(100 * (s.status === "done" ? 1 : s.progress))}%`;
  const state = el.querySelector(".state");
  if (s.status === "failed") state.textContent = "failed: " + s.error;
  else if (s.status === "done") state.textContent = "done";
  else state.textContent = s.status === "queued" ? `queued: starts when an analysis worker is free ${s.message || ""}`
    : `diagnosing: ${(100 * s.progress).toFixed(0)} % ${s.message || ""}`;
  if (s.status === "done" && s.result && !el.querySelector(".result ul")) {
    const r = s.result;
    const items = r.findings.length
      ? r.findings.map((f) => `<li><b>${f.effect}</b>: ${f.summary}</li>`).join("")
      : "<li>no findings: the nominal model fits within the noise</li>";
    el.querySelector(".result").innerHTML = `<ul>${items}</ul><button class="open-report">Open the report here</button> <a href="${s.report}" target="_blank">in a new tab</a>`;
    el.querySelector(".open-report").onclick = (ev) => {
      const fr = el.querySelector("iframe");
      if (fr) { fr.remove(); ev.target.textContent = "Open the report here"; return; }
      const f = document.createElement("iframe");
      f.title = `diagnosis report of ${s.recording}`;
      f.src = s.report;
      el.appendChild(f);
      ev.target.textContent = "Close the report";
    };
  }
}

async function followJob(id, restored = false) {
  for (let first = true; ; first = false) {
    let s;
    try { s = await api("GET", `/api/diagnose/${id}`); } catch (e) { return; }
    showJob(s);
    if (s.status === "done" || s.status === "failed") {
      if (restored && first) return;       // finished before this page loaded: shown, not news
      log(`Diagnosis of ${s.recording}: ${s.status === "done" ? `done, ${s.result.findings.length} finding(s)` : "failed: " + s.error}`, s.status === "failed" ? "error" : "info");
      return;
    }
    await new Promise((res) => setTimeout(res, 500));
  }
}

async function startJob(promise) {
  try {
    const r = await promise;
    say("diag-status", `diagnosis of ${r.recording} started`);
    showJob({ ...r, progress: 0, source: r.source || "stored" });
    followJob(r.job);
  } catch (e) { say("diag-status", e.message, false); }
}
function diagnoseStored(name) {
  selectTab("diagnosis");
  startJob(api("POST", "/api/diagnose?recording=" + encodeURIComponent(name)));
}
$("diag-upload").onclick = async () => {
  const f = $("diag-file").files[0];
  if (!f) return say("diag-status", "choose a recording file first", false);
  startJob(api("POST", "/api/diagnose?filename=" + encodeURIComponent(f.name), await f.arrayBuffer(),
    { raw: true, contentType: f.name.endsWith(".gz") ? "application/gzip" : "text/csv" }));
};
async function restoreJobs() {
  try {
    for (const j of await api("GET", "/api/diagnose")) { showJob(j); followJob(j.job, true); }
  } catch (e) { /* diagnosis not installed */ }
}

// ---------------------------------------------------------------- two or more vehicles
function otherVehicles() {
  if (!fleet) return [];
  return fleet.vehicles.filter((v) => v.name !== vehicle && v.position_m)
    .map((v) => ({ name: v.name, x: v.position_m[0], y: v.position_m[1], yaw: v.yaw_rad, plan: (otherPlans[v.name] || [])[1] || null }));
}

function fleetWords(v) {
  let w = STATE_WORDS[v.state] || v.state || "?";
  if (v.plan_time_s != null && v.state === "continuous_hover") w = `following the plan (${v.plan_time_s.toFixed(1)} s)`;
  return w;
}

async function refreshFleet() {
  try { fleet = await api("GET", "/api/fleet"); } catch (e) { return; }
  const rows = $("fleet-rows");
  rows.innerHTML = "";
  for (const v of fleet.vehicles) {
    const tr = document.createElement("tr");
    tr.dataset.vehicle = v.name;
    tr.className = v.name === vehicle ? "selected" : "";
    tr.innerHTML = `<td><button type="button">${v.name}</button></td><td class="state"></td><td></td>`;
    tr.children[1].textContent = fleetWords(v);
    tr.children[2].textContent = v.mission || "none";
    tr.querySelector("button").onclick = () => selectVehicle(v.name);
    rows.appendChild(tr);
    // another vehicle's plan for the map, fetched again when it starts another flight
    if (v.name !== vehicle && (otherPlans[v.name] || [])[0] !== v.recording) {
      otherPlans[v.name] = [v.recording, null];
      api("GET", "/api/mission/overview", undefined, { vehicle: v.name })
        .then((ov) => { if (otherPlans[v.name][0] === v.recording) otherPlans[v.name][1] = ov.plan ? ov.plan.path : null; })
        .catch(() => {});
    }
  }
  showSeparation();
}

function showSeparation() {
  const pairs = (fleet.separation || []).filter((p) => p.now_m != null);
  if (!pairs.length) return pill("separation", "separation: ?", "fleet-only");
  const p = pairs.reduce((a, b) => (b.now_m < a.now_m ? b : a));
  const planned = fleet.mission && fleet.mission.min_separation_m;
  const level = p.now_m < p.contact_m ? "bad blink" : planned && p.now_m < planned ? "warn" : "ok";
  pill("separation", `separation ${p.a}-${p.b}: ${p.now_m.toFixed(2)} m, least ${p.min_m.toFixed(2)} m`, level + " fleet-only");
  $("separation").dataset.nowM = p.now_m;
  $("separation").dataset.minM = p.min_m;
  const closer = planned && p.now_m < planned;
  if (closer && !closerTold) log(`${p.a} and ${p.b} are ${p.now_m.toFixed(2)} m apart, closer than the plan's ${planned} m` +
    (p.now_m < p.contact_m ? `: their cages (${p.contact_m.toFixed(2)} m) touch` : ""), p.now_m < p.contact_m ? "error" : "warn");
  closerTold = closer;
}

async function selectVehicle(name) {
  if (name === vehicle) return;
  vehicle = name;
  store.set("vehicle", name);
  $("vehicle-select").value = name;
  buf.length = 0; track.length = 0; missWindow.length = 0;
  currentRecording = null; overview = null; lowBatteryTold = 0; lastFrame = null; lastPose = null;
  if (ws) { ws.onclose = null; ws.close(); }
  buildLiveCharts();           // its own motors (another airframe may have other rotors)
  connect();
  log(`The console shows and commands ${name}.`);
  await Promise.all([refreshOverview(), refreshFleet(), restoreHistory(), api("GET", "/api/params").then(renderGains).catch(() => {}),
    api("GET", "/api/console/config").then((c) => Object.assign(cfg, c)).catch(() => {})]);
}
$("vehicle-select").onchange = () => selectVehicle($("vehicle-select").value);

async function everyVehicle(name) {
  const done = [], refused = [];
  await Promise.all(fleet.vehicles.map((v) => api("POST", "/api/vehicle/" + name, undefined, { vehicle: v.name })
    .then((r) => done.push([v.name, r || {}])).catch((e) => refused.push(`${v.name}: ${e.message}`))));
  const landed = done.filter(([, r]) => !r.disarmed).map(([n]) => n).sort(), disarmed = done.filter(([, r]) => r.disarmed).map(([n]) => n).sort();
  const parts = name === "land"
    ? [landed.length ? `Landing ${landed.join(" and ")}` : "", disarmed.length ? `disarmed ${disarmed.join(" and ")} (on the ground)` : ""].filter(Boolean)
    : [`Abort, motors stopped on ${done.map(([n]) => n).sort().join(" and ")}`];
  const text = (parts.join("; ") || "no vehicle") + (refused.length ? `; refused: ${refused.join("; ")}` : ".");
  say("fleet-status", text.charAt(0).toUpperCase() + text.slice(1), !refused.length);
  if (refused.length) log(text, "error");
  pollEvents();
}
$("land-all").onclick = () => everyVehicle("land");
$("abort-all").onclick = () => everyVehicle("abort");

// ---------------------------------------------------------------- status, layout, tabs
const missWindow = [];
// A first run compiles the simulator while the console already answers: the loop light says how far, and Arm
// and Take off stay disabled (with the reason on hover) until the loop runs; Land and Abort always work.
const NEEDS_LOOP = ["arm", "takeoff"];
let wasPreparing = false;
function preparingShown(p) {
  for (const id of NEEDS_LOOP) {
    $(id).disabled = !!p;
    $(id).title = p ? `${p.text}: ${id === "arm" ? "Arm" : "Take off"} waits for the control loop` : "";
  }
  if (p) {
    pill("loop", p.text, "warn");
    $("loop").title = "the flight loop compiles once, on a first run (cached for the next); the console works meanwhile";
    if (!wasPreparing) log(`${p.text}: Arm is enabled once the control loop runs`);
  } else if (wasPreparing) log("the simulator is ready: Arm a mission to fly");
  wasPreparing = !!p;
  return !!p;
}
async function refreshStatus() {
  try {
    const s = await api("GET", "/api/status");
    if (preparingShown(s.preparing)) return;
    const l = s.loop;
    const now = performance.now();
    missWindow.push([now, l.deadline_misses, l.ticks]);
    const winMs = 1000 * ((cfg.loop && cfg.loop.window_s) || 10);
    while (missWindow.length > 1 && now - missWindow[0][0] > winMs) missWindow.shift();
    const [, m0, t0] = missWindow[0];
    const dm = l.deadline_misses - m0, dt = Math.max(1, l.ticks - t0);
    const frac = dm / dt, badFrac = (cfg.loop && cfg.loop.bad_miss_fraction) || 0.01;
    const level = s.error ? "bad blink" : frac > badFrac ? "bad" : dm > 0 ? "warn" : "ok";
    pill("loop", s.error ? `loop: ${s.error}` : `loop: ${dm} late in ${Math.round(winMs / 1000)} s, p99 ${l.tick_p99_ms.toFixed(2)} ms`, level);
    $("loop").title = `control loop at ${l.rate_hz.toFixed(0)} Hz: ${dm} of ${dt} ticks late in the last ${Math.round(winMs / 1000)} s, ` +
      `${l.deadline_misses} late since start; worst tick ${l.tick_worst_ms.toFixed(2)} ms`;
    if (overview && overview.plan && s.mission) refreshOverview();
  } catch (e) { pill("loop", "loop: server not answering", "bad"); }
}

// The lease lapses after control_lease_s without use: while this page holds it, a heartbeat keeps it
// (a quarter of the lease period apart, so one lost request does not lose control).  A heartbeat never
// hands out a new lease: when it is refused, control is lost and the banner says so.
let heartbeatTimer = null, lastBeat = 0;
function leaseBanner(text) {
  const b = $("lease-banner");
  b.hidden = !text;
  b.textContent = text ? `Control lost: ${text}. Land and Abort still work; Take control again for the rest.` : "";
}
async function heartbeat() {
  if (!lease) return;
  lastBeat = performance.now();
  try {
    await api("POST", "/api/control/heartbeat");
    leaseBanner(null);
  } catch (e) {
    if (e.status === 409 || e.status === 403 || e.status === 401) {
      lease = ""; sessionStorage.removeItem("qball.lease");
      leaseBanner(e.message);
      say("control-status", "control lost: " + e.message, false);
      log("Control lost: " + e.message, "warn");
    }   // the server not answering is shown by the health lights; keep the lease and retry
  }
}
const beatEveryMs = () => 1000 * Math.max(0.5, (cfg.lease_s || 60) / 4);
function startHeartbeat() {
  if (heartbeatTimer) clearInterval(heartbeatTimer);
  heartbeatTimer = setInterval(heartbeat, beatEveryMs());
}
// a hidden tab's timers are throttled (to once a minute in Chrome), its WebSocket is not: beat from there too
function heartbeatIfDue() { if (lease && performance.now() - lastBeat > beatEveryMs()) heartbeat(); }

// What the station did on its own (low battery landing, mission end) and its battery level, in words
let interlockTold = null;
function showInterlock(s) {
  // the station writes it in its log (backend/station_log.py): fetched with the other consoles' messages
  if (s.interlock && s.interlock !== interlockTold) pollEvents();
  interlockTold = s.interlock || null;
}

function selectTab(name) {
  for (const b of document.querySelectorAll(".tabbar button")) b.setAttribute("aria-selected", String(b.dataset.tab === name));
  for (const t of document.querySelectorAll(".tab")) t.classList.toggle("active", t.id === "tab-" + name);
  store.set("tab", name);
  if (name === "recordings") refreshRecordings();
}
for (const b of document.querySelectorAll(".tabbar button")) b.onclick = () => selectTab(b.dataset.tab);

function setViewSize(v) {
  document.body.classList.remove("view-wide", "view-tall", "view-max");
  if (v !== "normal") document.body.classList.add("view-" + v);
  $("view-size").value = v;
  store.set("viewSize", v);
}
$("view-size").onchange = () => setViewSize($("view-size").value);

// The 3D view's mode: off (not loaded: the lightest page), low rate or full.  The browser renders the scene
// when it changes, so the rate the station sends at is what the page pays; one scene serves every console,
// so the rate is the one chosen last.  The choice is this browser's (remembered).
let viewUrl = "";
async function setViewMode(mode, onLoad = false) {
  if (!["off", "low", "full"].includes(mode)) mode = "low";
  $("view-mode").value = mode;
  store.set("viewMode", mode);
  const frame = $("viser");
  $("view-off").hidden = mode !== "off" || !viewUrl;
  frame.hidden = mode === "off" && !!viewUrl;
  if (mode === "off") { if (frame.getAttribute("src")) frame.removeAttribute("src"); document.body.dataset.view = "off"; return; }
  if (!viewUrl) return;
  // the rate is the station's (it costs its CPU): a page loaded without the token shows the view at the rate
  // in force and asks for nothing (a refused request on every load would only be noise)
  if (!(onLoad && !$("token").value.trim())) {
    try { await api("POST", "/api/view", { mode }, { vehicle: "" }); } catch (e) { say("command-status", "3D view: " + e.message, false); }
  }
  if (frame.getAttribute("src") !== viewUrl) frame.src = viewUrl;
  document.body.dataset.view = mode;
}
$("view-mode").onchange = () => setViewMode($("view-mode").value);
$("view-close").onclick = () => setViewSize("normal");
$("chart-window").onchange = () => store.set("chartWindow", $("chart-window").value);

async function init() {
  $("token").value = sessionStorage.getItem("qball.token") || "";
  $("operator").value = store.get("operator", "operator");
  $("plan-frame").value = store.get("planFrame", "ned");
  $("chart-window").value = store.get("chartWindow", "20");
  $("response-loop").value = store.get("responseLoop", "height");
  setViewSize(store.get("viewSize", "normal"));
  selectTab(store.get("tab", "telemetry"));
  mapLegend();
  buildLiveCharts();
  const [base, extra] = await Promise.all([api("GET", "/api/config"), api("GET", "/api/console/config")]);
  cfg = { ...base, ...extra };
  const names = cfg.vehicles || [];
  if (names.length > 1) {
    document.body.classList.add("fleet");
    for (const n of names) $("vehicle-select").add(new Option(n, n));
    const keep = store.get("vehicle", names[0]);
    vehicle = names.includes(keep) ? keep : names[0];
    $("vehicle-select").value = vehicle;
  }
  buildLiveCharts();           // the vehicle's own motors, now that the station has said them
  if (cfg.viser_port) viewUrl = `${location.protocol}//${location.hostname}:${cfg.viser_port}/`;
  else { $("view").querySelector("h2").textContent = "3D view (not started)"; $("view-mode").disabled = true; }
  setViewMode(store.get("viewMode", "low"), true);
  // telemetry, the station's memory and control first: the gains' metadata (slider ranges checked for
  // stability) can take seconds on a loaded station
  const remembered = Promise.all([restoreHistory(), pollEvents()]);
  connect();
  requestAnimationFrame(drawAll);
  if (lease && $("token").value.trim()) retakeControl();
  startHeartbeat();
  gainsMeta = await api("GET", "/api/gains/meta");
  renderGains(await api("GET", "/api/params"));
  await Promise.all([refreshMissionKinds().then(refreshMissions), refreshPresets(), refreshRecordings(), refreshOverview()]);
  const sel = store.get("recording", "");
  if (sel && activeTab() === "recordings" && [...$("recordings").children].some((tr) => tr.dataset.name === sel)) showRecording(sel);
  restoreJobs();
  await remembered;
  refreshStatus();
  setInterval(refreshStatus, 1000);
  setInterval(pollEvents, 1000);
  setInterval(refreshRecordings, 5000);
  if (vehicle) { refreshFleet(); setInterval(refreshFleet, 300); }
}
init().catch((e) => log("The console could not start: " + e.message, "error"));
