// Small canvas drawing for the console (the lab has no internet, so no charting library from a CDN):
// time charts with axes, units and legends, the attitude indicator, the top-down map.
"use strict";

const DPR = () => window.devicePixelRatio || 1;

// Size the canvas' pixels to its CSS box (so lines stay sharp and nothing is stretched); returns [w, h] in CSS px.
function fitCanvas(canvas) {
  const r = canvas.getBoundingClientRect();
  const w = Math.max(50, Math.round(r.width)), h = Math.max(50, Math.round(r.height));
  const d = DPR();
  if (canvas.width !== Math.round(w * d) || canvas.height !== Math.round(h * d)) {
    canvas.width = Math.round(w * d); canvas.height = Math.round(h * d);
  }
  const ctx = canvas.getContext("2d");
  ctx.setTransform(d, 0, 0, d, 0, 0);
  return [ctx, w, h];
}

// 1, 2, 5 x 10^k steps giving about `count` ticks over [lo, hi]
function niceTicks(lo, hi, count) {
  const span = hi - lo;
  if (!(span > 0)) return [lo];
  const raw = span / Math.max(1, count);
  const mag = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw) || 10 * mag;
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
  return out;
}

function fmtTick(v, step) {
  const digits = step >= 1 ? 0 : Math.min(4, Math.ceil(-Math.log10(step)));
  return v.toFixed(digits);
}

// A time chart: title with unit, HTML legend, y ticks, time axis in seconds.
class TimeChart {
  constructor(container, opts) {
    this.opts = opts;
    this.el = document.createElement("div");
    this.el.className = "chart";
    if (opts.id) this.el.id = opts.id;
    const legend = opts.series.map((s) => `<span class="key"><i style="border-color:${s.color};border-style:${s.dash ? "dotted" : "solid"}"></i>${s.label}</span>`).join("");
    this.el.innerHTML = `<div class="chart-head"><b>${opts.title}</b> <span class="unit">(${opts.unit})</span><span class="legend">${legend}</span></div>`;
    this.canvas = document.createElement("canvas");
    this.canvas.setAttribute("aria-label", `${opts.title} (${opts.unit})`);
    this.el.appendChild(this.canvas);
    container.appendChild(this.el);
    this.markers = [];
  }

  // frames: objects with .t; [t0, t1]: the time window; undefined values and nulls are gaps
  draw(frames, t0, t1) {
    const [ctx, W, H] = fitCanvas(this.canvas);
    ctx.clearRect(0, 0, W, H);
    const L = 46, R = 6, T = 6, B = 18;
    const pw = W - L - R, ph = H - T - B;
    let lo = Infinity, hi = -Infinity;
    for (const s of this.opts.series) for (const f of frames) {
      if (f.t < t0) continue;
      const v = s.get(f);
      if (v != null && isFinite(v)) { if (v < lo) lo = v; if (v > hi) hi = v; }
    }
    const minSpan = this.opts.minSpan || 0.1;
    if (!isFinite(lo)) { lo = 0; hi = minSpan; }
    if (hi - lo < minSpan) { const m = (hi + lo) / 2; lo = m - minSpan / 2; hi = m + minSpan / 2; }
    const pad = (hi - lo) * 0.06; lo -= pad; hi += pad;
    const X = (t) => L + ((t - t0) / (t1 - t0)) * pw;
    const Y = (v) => T + ph - ((v - lo) / (hi - lo)) * ph;
    ctx.font = "10px system-ui, sans-serif"; ctx.lineWidth = 1;
    // grid and ticks
    const yt = niceTicks(lo, hi, Math.max(2, Math.floor(ph / 28)));
    const ys = yt.length > 1 ? yt[1] - yt[0] : 1;
    ctx.strokeStyle = "#e3e6ea"; ctx.fillStyle = "#555"; ctx.textAlign = "right"; ctx.textBaseline = "middle";
    for (const v of yt) { const y = Y(v); ctx.beginPath(); ctx.moveTo(L, y); ctx.lineTo(W - R, y); ctx.stroke(); ctx.fillText(fmtTick(v, ys), L - 4, y); }
    const xt = niceTicks(t0, t1, Math.max(2, Math.floor(pw / 70)));
    const xs = xt.length > 1 ? xt[1] - xt[0] : 1;
    ctx.textAlign = "center"; ctx.textBaseline = "top";
    for (const t of xt) { const x = X(t); ctx.beginPath(); ctx.moveTo(x, T); ctx.lineTo(x, T + ph); ctx.stroke(); if (x > L + 10) ctx.fillText(fmtTick(t, xs), x, T + ph + 3); }
    ctx.textAlign = "left"; ctx.fillText("t (s)", 2, T + ph + 5);   // in the margin, clear of the tick labels
    ctx.strokeStyle = "#9aa3ad"; ctx.strokeRect(L, T, pw, ph);
    // markers (e.g. gains applied)
    ctx.strokeStyle = "#ef6c00"; ctx.setLineDash([2, 2]);
    for (const m of this.markers) if (m >= t0 && m <= t1) { ctx.beginPath(); ctx.moveTo(X(m), T); ctx.lineTo(X(m), T + ph); ctx.stroke(); }
    // series
    ctx.save(); ctx.beginPath(); ctx.rect(L, T, pw, ph); ctx.clip();
    for (const s of this.opts.series) {
      ctx.strokeStyle = s.color; ctx.setLineDash(s.dash ? [4, 3] : []); ctx.lineWidth = s.width || 1.4; ctx.beginPath();
      let pen = false;
      for (const f of frames) {
        if (f.t < t0) continue;
        const v = s.get(f);
        if (v == null || !isFinite(v)) { pen = false; continue; }
        if (pen) ctx.lineTo(X(f.t), Y(v)); else { ctx.moveTo(X(f.t), Y(v)); pen = true; }
      }
      ctx.stroke();
    }
    ctx.restore(); ctx.setLineDash([]);
  }
}

// Attitude indicator. Our convention (README): positive roll puts the right side down and positive pitch the
// nose down, so the horizon turns by -roll on screen and rises (more ground shown) with positive pitch.
function drawAttitude(canvas, rollRad, pitchRad, yawRad) {
  const [ctx, W, H] = fitCanvas(canvas);
  const cx = W / 2, cy = H / 2, r = Math.min(W, H) / 2 - 4;
  const deg = 180 / Math.PI;
  const pxPerDeg = r / 25;
  ctx.clearRect(0, 0, W, H);
  ctx.save();
  ctx.beginPath(); ctx.arc(cx, cy, r, 0, 2 * Math.PI); ctx.clip();
  const ok = rollRad != null && pitchRad != null && isFinite(rollRad) && isFinite(pitchRad);
  const roll = ok ? rollRad : 0, pitch = ok ? pitchRad : 0;
  ctx.translate(cx, cy); ctx.rotate(-roll); ctx.translate(0, -pitch * deg * pxPerDeg);
  ctx.fillStyle = ok ? "#4a90d9" : "#aaa"; ctx.fillRect(-2 * r, -4 * r, 4 * r, 4 * r);
  ctx.fillStyle = ok ? "#8d6e4a" : "#888"; ctx.fillRect(-2 * r, 0, 4 * r, 4 * r);
  ctx.strokeStyle = "#fff"; ctx.fillStyle = "#fff"; ctx.lineWidth = 1.5;
  ctx.beginPath(); ctx.moveTo(-2 * r, 0); ctx.lineTo(2 * r, 0); ctx.stroke();
  ctx.font = "9px system-ui, sans-serif"; ctx.textBaseline = "middle";
  for (let p = -20; p <= 20; p += 5) {
    if (!p) continue;
    const y = p * pxPerDeg, w = p % 10 ? r * 0.15 : r * 0.3;
    ctx.lineWidth = 1; ctx.beginPath(); ctx.moveTo(-w, y); ctx.lineTo(w, y); ctx.stroke();
    if (!(p % 10)) ctx.fillText(String(Math.abs(p)), w + 3, y);
  }
  ctx.restore();
  // roll scale and pointer (fixed to the vehicle)
  ctx.save(); ctx.translate(cx, cy);
  ctx.strokeStyle = "#222"; ctx.lineWidth = 1;
  for (const a of [-45, -30, -20, -10, 0, 10, 20, 30, 45]) {
    const t = (a - 90) / deg;
    ctx.beginPath(); ctx.moveTo(Math.cos(t) * r, Math.sin(t) * r); ctx.lineTo(Math.cos(t) * (r - (a % 30 ? 5 : 9)), Math.sin(t) * (r - (a % 30 ? 5 : 9))); ctx.stroke();
  }
  ctx.rotate(-roll);
  ctx.fillStyle = "#ffd600"; ctx.beginPath(); ctx.moveTo(0, -r + 10); ctx.lineTo(-5, -r + 18); ctx.lineTo(5, -r + 18); ctx.fill();
  ctx.restore();
  // vehicle symbol
  ctx.strokeStyle = "#ffd600"; ctx.lineWidth = 3;
  ctx.beginPath(); ctx.moveTo(cx - r * 0.5, cy); ctx.lineTo(cx - r * 0.15, cy); ctx.lineTo(cx, cy + 8); ctx.lineTo(cx + r * 0.15, cy); ctx.lineTo(cx + r * 0.5, cy); ctx.stroke();
  ctx.lineWidth = 1; ctx.strokeStyle = "#333"; ctx.beginPath(); ctx.arc(cx, cy, r, 0, 2 * Math.PI); ctx.stroke();
  ctx.fillStyle = "#111"; ctx.font = "11px system-ui, sans-serif"; ctx.textAlign = "left"; ctx.textBaseline = "top";
  const f = (v) => (v == null || !isFinite(v) ? "?" : (v * deg).toFixed(1));
  ctx.fillText(`roll ${f(rollRad)}`, 2, 2); ctx.textAlign = "right"; ctx.fillText(`pitch ${f(pitchRad)}`, W - 2, 2);
  ctx.textAlign = "center"; ctx.textBaseline = "bottom"; ctx.fillText(`heading ${f(yawRad)} (left +)`, cx, H - 1);
}

// Top-down map of W (x North up, y West to the left): zone, obstacles, waypoints, plan, ground track, vehicle.
// scene: {bounds: {x:[lo,hi], y:[lo,hi]}, zone, obstacles, waypoints, plan, track: [[x,y]], vehicle: {x,y,yaw}, cmd: {x,y}}
function drawMap(canvas, scene) {
  const [ctx, W, H] = fitCanvas(canvas);
  ctx.clearRect(0, 0, W, H);
  const b = scene.bounds;
  const m = 18;
  // screen right is East = -y, screen up is North = +x
  const spanE = b.y[1] - b.y[0], spanN = b.x[1] - b.x[0];
  const s = Math.min((W - 2 * m) / spanE, (H - 2 * m) / spanN);
  const ox = W / 2, oy = H / 2, cyW = (b.y[0] + b.y[1]) / 2, cxW = (b.x[0] + b.x[1]) / 2;
  const P = (x, y) => [ox - (y - cyW) * s, oy - (x - cxW) * s];
  ctx.fillStyle = "#fbfbfc"; ctx.fillRect(0, 0, W, H);
  // grid every 0.5 m
  ctx.strokeStyle = "#eceef1"; ctx.lineWidth = 1; ctx.font = "9px system-ui, sans-serif"; ctx.fillStyle = "#888";
  for (let x = Math.ceil(b.x[0] * 2) / 2; x <= b.x[1]; x += 0.5) { const [a0, y0] = P(x, b.y[0]), [a1] = P(x, b.y[1]); ctx.beginPath(); ctx.moveTo(a0, y0); ctx.lineTo(a1, y0); ctx.stroke(); if (Number.isInteger(x)) { ctx.textAlign = "left"; ctx.textBaseline = "middle"; ctx.fillText(`${x}`, 2, y0); } }
  for (let y = Math.ceil(b.y[0] * 2) / 2; y <= b.y[1]; y += 0.5) { const [x0, a0] = P(b.x[0], y), [, a1] = P(b.x[1], y); ctx.beginPath(); ctx.moveTo(x0, a0); ctx.lineTo(x0, a1); ctx.stroke(); if (Number.isInteger(y)) { ctx.textAlign = "center"; ctx.textBaseline = "bottom"; ctx.fillText(`${y}`, x0, H - 1); } }
  // axes through the origin, labelled
  ctx.strokeStyle = "#c5cad1"; const [ax, ay] = P(0, 0);
  ctx.beginPath(); ctx.moveTo(ax, 0); ctx.lineTo(ax, H); ctx.moveTo(0, ay); ctx.lineTo(W, ay); ctx.stroke();
  ctx.fillStyle = "#444"; ctx.textAlign = "left"; ctx.textBaseline = "top"; ctx.fillText("x North", ax + 3, 2);
  ctx.textAlign = "left"; ctx.textBaseline = "bottom"; ctx.fillText("y West", 14, ay - 2);
  if (scene.zone) {
    const [x0, y0] = P(scene.zone.x_m[1], scene.zone.y_m[1]), [x1, y1] = P(scene.zone.x_m[0], scene.zone.y_m[0]);
    ctx.strokeStyle = "#2e7d32"; ctx.setLineDash([5, 4]); ctx.strokeRect(x0, y0, x1 - x0, y1 - y0); ctx.setLineDash([]);
  }
  for (const o of scene.obstacles || []) {
    if (o.center_m && o.radius_m) {
      const [x, y] = P(o.center_m[0], o.center_m[1]);
      ctx.fillStyle = "rgba(183,28,28,.25)"; ctx.strokeStyle = "#b71c1c";
      ctx.beginPath(); ctx.arc(x, y, o.radius_m * s, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
    }
  }
  if (scene.plan && scene.plan.length > 1) {
    ctx.strokeStyle = "#6a1b9a"; ctx.lineWidth = 2; ctx.setLineDash([6, 4]); ctx.beginPath();
    scene.plan.forEach((p, i) => { const [x, y] = P(p[0], p[1]); i ? ctx.lineTo(x, y) : ctx.moveTo(x, y); });
    ctx.stroke(); ctx.setLineDash([]); ctx.lineWidth = 1;
  }
  // the other vehicles: their plans, their positions and names, the line to the one shown (separation)
  for (const o of scene.others || []) {
    if (o.plan && o.plan.length > 1) {
      ctx.strokeStyle = "#90a4ae"; ctx.lineWidth = 2; ctx.setLineDash([6, 4]); ctx.beginPath();
      o.plan.forEach((p, i) => { const [x, y] = P(p[0], p[1]); i ? ctx.lineTo(x, y) : ctx.moveTo(x, y); });
      ctx.stroke(); ctx.setLineDash([]); ctx.lineWidth = 1;
    }
  }
  const wps = scene.waypoints || [];
  if (wps.length) {
    ctx.strokeStyle = "#1565c0"; ctx.beginPath();
    wps.forEach((w, i) => { const [x, y] = P(w.x_m, w.y_m); i ? ctx.lineTo(x, y) : ctx.moveTo(x, y); }); ctx.stroke();
    wps.forEach((w, i) => {
      const [x, y] = P(w.x_m, w.y_m);
      ctx.fillStyle = i === scene.activeWp ? "#ef6c00" : "#1565c0";
      ctx.beginPath(); ctx.arc(x, y, 7, 0, 2 * Math.PI); ctx.fill();
      ctx.fillStyle = "#fff"; ctx.textAlign = "center"; ctx.textBaseline = "middle"; ctx.font = "bold 9px system-ui, sans-serif"; ctx.fillText(String(i), x, y);
    });
  }
  const tr = scene.track || [];
  if (tr.length > 1) {
    ctx.strokeStyle = "#111"; ctx.lineWidth = 1.5; ctx.beginPath(); let pen = false;
    for (const p of tr) { if (p[0] == null || p[1] == null) { pen = false; continue; } const [x, y] = P(p[0], p[1]); pen ? ctx.lineTo(x, y) : ctx.moveTo(x, y); pen = true; }
    ctx.stroke(); ctx.lineWidth = 1;
  }
  if (scene.cmd && scene.cmd.x != null) {
    const [x, y] = P(scene.cmd.x, scene.cmd.y);
    ctx.strokeStyle = "#ef6c00"; ctx.beginPath(); ctx.moveTo(x - 6, y); ctx.lineTo(x + 6, y); ctx.moveTo(x, y - 6); ctx.lineTo(x, y + 6); ctx.stroke();
  }
  const v = scene.vehicle;
  for (const o of scene.others || []) {
    const [x, y] = P(o.x, o.y);
    if (v && v.x != null && v.y != null) {
      const [vx, vy] = P(v.x, v.y);
      ctx.strokeStyle = "#b0bec5"; ctx.setLineDash([2, 3]); ctx.beginPath(); ctx.moveTo(vx, vy); ctx.lineTo(x, y); ctx.stroke(); ctx.setLineDash([]);
    }
    ctx.fillStyle = "#455a64"; ctx.beginPath(); ctx.arc(x, y, 7, 0, 2 * Math.PI); ctx.fill();
    ctx.textAlign = "left"; ctx.textBaseline = "middle"; ctx.font = "bold 10px system-ui, sans-serif"; ctx.fillText(o.name, x + 9, y);
  }
  if (v && v.x != null && v.y != null) {
    const [x, y] = P(v.x, v.y);
    const yaw = v.yaw || 0;     // nose direction in W: (cos yaw, sin yaw); on screen: up is +x, left is +y
    const dx = -Math.sin(yaw), dy = -Math.cos(yaw);
    ctx.fillStyle = "#d50000"; ctx.beginPath();
    ctx.moveTo(x + dx * 11, y + dy * 11); ctx.lineTo(x - dy * 6 - dx * 5, y + dx * 6 - dy * 5); ctx.lineTo(x + dy * 6 - dx * 5, y - dx * 6 - dy * 5);
    ctx.closePath(); ctx.fill();
    if (v.name) { ctx.textAlign = "left"; ctx.textBaseline = "middle"; ctx.font = "bold 10px system-ui, sans-serif"; ctx.fillText(v.name, x + 12, y); }
  }
}

window.QChart = { TimeChart, drawAttitude, drawMap, fitCanvas, niceTicks };
