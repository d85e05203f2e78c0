// fsgw dash: renders the fleet snapshot streamed by the server (server-sent events, event "fleet").
// Everything from the wire is treated as text (textContent, never innerHTML) and drawn defensively.
"use strict";

const COLORS = { NOMINAL: "#2e9d5b", FAILSAFE: "#d9443a", STANDSTILL: "#c9a227" };
const STAGES = ["cycle", "frame", "prediction", "intended_check", "failsafe", "total"];
const STAGE_COLORS = ["#e6e9ec", "#8a949e", "#4aa3df", "#9b6ad6", "#e08a3c", "#2e9d5b"];
const cards = new Map();      // vid -> {el, mapRev, lanes}
let frames = 0;

function fmt(x, d = 1) { return (typeof x === "number" && isFinite(x)) ? x.toFixed(d) : "-"; }
function q(el, sel) { return el.querySelector(sel); }
function setText(el, text) { if (el.textContent !== text) el.textContent = text; }

function card(vid) {
  let c = cards.get(vid);
  if (c) return c;
  const el = document.getElementById("vehicle-tpl").content.firstElementChild.cloneNode(true);
  el.dataset.vehicle = vid;
  q(el, ".vid").textContent = vid;
  const legend = q(el, ".legend");
  STAGES.forEach((s, i) => {
    const sp = document.createElement("span");
    sp.style.color = STAGE_COLORS[i];
    sp.textContent = "\u25A0 " + (s === "cycle" ? "cycle (to command)" : s);
    legend.appendChild(sp);
  });
  const fleet = document.getElementById("fleet");
  const after = [...cards.keys()].filter(k => k > vid).sort()[0];
  fleet.insertBefore(el, after ? cards.get(after).el : null);
  c = { el, mapRev: -1, lanes: [], fetching: false };
  cards.set(vid, c);
  document.getElementById("empty").hidden = true;
  return c;
}

function render(doc) {
  frames += 1;
  const cnt = doc.counters || {};
  setText(document.getElementById("counters"),
    `samples ${cnt.received || 0} · accepted ${cnt.accepted || 0} · malformed ${cnt.malformed || 0} · ` +
    `oversized ${cnt.oversized || 0} · unknown keys ${cnt.unknown_key || 0}`);
  document.getElementById("counters").dataset.malformed = String(cnt.malformed || 0);
  document.getElementById("counters").dataset.oversized = String(cnt.oversized || 0);
  for (const v of (doc.vehicles || [])) {
    try { renderVehicle(v); } catch (e) { console.error("render", v && v.vid, e); }
  }
}

function renderVehicle(v) {
  const c = card(String(v.vid));
  const el = c.el;
  const last = v.last || {};
  el.dataset.alive = String(!!v.alive);
  const alive = q(el, ".alive");
  alive.dataset.state = v.state;
  setText(alive, v.state);
  const mode = q(el, ".mode");
  mode.dataset.mode = last.mode || "";
  setText(mode, last.mode || "no data");
  const verdict = q(el, ".verdict");
  verdict.dataset.verdict = last.verdict || "";
  setText(verdict, last.verdict || "");
  setText(q(el, ".cycle"), last.cycle === undefined ? "-" : String(last.cycle));
  setText(q(el, ".ttr"), fmt(v.ttr_in_execution, 2) + " s");
  setText(q(el, ".median"), fmt(v.cycle_ms && v.cycle_ms.median) + " ms");
  setText(q(el, ".p99"), fmt(v.cycle_ms && v.cycle_ms.p99) + " ms");
  setText(q(el, ".budget"), fmt(v.budget_ms, 0) + " ms");
  setText(q(el, ".ninterventions"), String(v.interventions_total || 0));
  const runs = q(el, ".run");
  runs.dataset.run = String(v.run || 1);
  setText(runs, (v.run || 1) > 1 ? `run ${v.run}: the gateway restarted (history since then)` : "");
  setText(q(el, ".reason"), last.reason ? "reason: " + last.reason : "");
  renderFaults(el, v);
  renderInterventions(el, v);
  drawTimeline(q(el, "canvas.timeline"), v.timeline || []);
  drawStages(q(el, "canvas.stages"), v.series || [], v.budget_ms);
  if (v.map_rev !== c.mapRev && !c.fetching) fetchMap(c, v.vid, v.map_rev);
  drawXY(q(el, "canvas.xy"), c.lanes, v.ego, v.trajectory, v.objects || []);
}

function renderFaults(el, v) {
  const box = q(el, ".faults");
  const key = (v.faults || []).join(",");
  if (box.dataset.key !== key) {
    box.dataset.key = key;
    box.replaceChildren();
    if (!v.faults || !v.faults.length) {
      const s = document.createElement("span"); s.className = "none"; s.textContent = "no fault raised";
      box.appendChild(s);
    }
    for (const f of (v.faults || [])) {
      const s = document.createElement("span"); s.className = "chip"; s.textContent = f; box.appendChild(s);
    }
  }
  const hist = q(el, ".fault-history");
  const ev = v.fault_events || [];
  const hkey = ev.length ? ev.length + ":" + ev[ev.length - 1].t : "0";
  if (hist.dataset.key !== hkey) {
    hist.dataset.key = hkey;
    hist.replaceChildren(...ev.slice().reverse().map(e => {
      const li = document.createElement("li");
      li.textContent = `t=${fmt(e.t, 2)} s ${e.fault} ${e.event}`;
      return li;
    }));
  }
}

function renderInterventions(el, v) {
  const body = q(el, "table.interventions tbody");
  const list = v.interventions || [];
  const key = (v.interventions_total || 0) + ":" + list.length;
  if (body.dataset.key === key) return;
  body.dataset.key = key;
  body.replaceChildren(...list.slice().reverse().map(iv => {
    const tr = document.createElement("tr");
    tr.className = "intervention";
    for (const val of [fmt(iv.t, 2), String(iv.cycle), fmt(iv.time_to_react, 2) + " s", iv.reason || ""]) {
      const td = document.createElement("td"); td.textContent = val; tr.appendChild(td);
    }
    return tr;
  }));
}

async function fetchMap(c, vid, rev) {
  c.fetching = true;
  try {
    const r = await fetch("api/map?vid=" + encodeURIComponent(vid));
    if (r.ok) { const d = await r.json(); c.lanes = Array.isArray(d.lanes) ? d.lanes : []; c.mapRev = d.map_rev; }
  } catch (e) { console.warn("map", e); }
  c.fetching = false;
}

function ctx2d(cv) {
  const g = cv.getContext("2d");
  g.clearRect(0, 0, cv.width, cv.height);
  return g;
}

function drawTimeline(cv, tl) {
  const g = ctx2d(cv);
  const W = cv.width, H = cv.height;
  g.fillStyle = "#0d1115"; g.fillRect(0, 0, W, H);
  if (!tl.length) return;
  const tEnd = tl[tl.length - 1][1];
  const span = Math.min(300, Math.max(30, 1.2 * (tEnd - tl[0][0])));      // grows to the last five minutes
  const t0 = tEnd - span;
  const X = t => (t - t0) / span * (W - 60) + 30;
  for (const [a, b, mode, verdict] of tl) {
    g.fillStyle = COLORS[mode] || "#6b7580";
    const x0 = Math.max(30, X(a)), x1 = Math.max(x0 + 1, X(b + 0.05));
    g.fillRect(x0, 4, x1 - x0, H - 22);
    if (verdict === "VERIFIED") { g.fillStyle = "#2b6cb0"; g.fillRect(x0, H - 16, Math.max(1, x1 - x0), 4); }
  }
  g.fillStyle = "#8a949e"; g.font = "11px sans-serif";
  const tick = span > 120 ? 60 : (span > 50 ? 10 : 5);
  for (let k = 0; k * tick <= span; k++) {
    const t = tEnd - k * tick;
    g.fillText(k ? (tick >= 60 ? `-${k} min` : `-${k * tick} s`) : "now", X(t) - 12, H - 2);
  }
}

// the y axis: the budget with room above it, or the p99 if higher, never beyond three budgets, so that one
// long cycle does not flatten the chart (the cycles above it are marked at the top)
function stagesAxis(series, budget) {
  const vals = series.map(s => s[1]).filter(y => typeof y === "number").sort((a, b) => a - b);
  const p99 = vals.length ? vals[Math.floor(0.99 * (vals.length - 1))] : 0;      // of the whole cycle
  const hasBudget = typeof budget === "number" && budget > 0;
  let ymax = Math.max(hasBudget ? 1.25 * budget : 0, 1.1 * p99, 1);
  if (hasBudget) ymax = Math.min(ymax, 3 * budget);
  return ymax;
}

function drawStages(cv, series, budget) {
  const g = ctx2d(cv);
  const W = cv.width, H = cv.height, L = 36, B = 18;
  g.fillStyle = "#0d1115"; g.fillRect(0, 0, W, H);
  cv.dataset.clipped = "0";
  if (series.length < 2) return;
  const ymax = stagesAxis(series, budget);
  const t0 = series[0][0], t1 = series[series.length - 1][0], span = Math.max(t1 - t0, 1e-3);
  const X = t => L + (t - t0) / span * (W - L - 4), Y = y => H - B - Math.min(y, ymax) / ymax * (H - B - 6);
  g.strokeStyle = "#2a3642"; g.fillStyle = "#8a949e"; g.font = "11px sans-serif"; g.lineWidth = 1;
  for (let k = 0; k <= 4; k++) {
    const y = ymax * k / 4; g.beginPath(); g.moveTo(L, Y(y)); g.lineTo(W, Y(y)); g.stroke();
    g.fillText(y.toFixed(0), 4, Y(y) + 4);
  }
  g.fillText(`last ${span.toFixed(0)} s`, W - 70, H - 4);
  STAGES.forEach((name, i) => {
    g.strokeStyle = STAGE_COLORS[i]; g.lineWidth = i === 0 ? 1.6 : 1; g.beginPath();
    let pen = false;
    for (const s of series) {
      const y = s[i + 1];
      if (typeof y !== "number") { pen = false; continue; }
      if (pen) g.lineTo(X(s[0]), Y(y)); else g.moveTo(X(s[0]), Y(y));
      pen = true;
    }
    g.stroke();
  });
  const over = series.filter(s => typeof s[1] === "number" && s[1] > ymax);
  g.fillStyle = "#d9443a";
  for (const s of over) {
    const x = X(s[0]);
    g.beginPath(); g.moveTo(x - 4, 10); g.lineTo(x + 4, 10); g.lineTo(x, 3); g.fill();
  }
  if (over.length) {
    const worst = Math.max(...over.map(s => s[1]));
    g.fillText(`${over.length} above ${ymax.toFixed(0)} ms (longest ${worst.toFixed(0)} ms)`, L + 6, 22);
  }
  cv.dataset.clipped = String(over.length);
  cv.dataset.ymax = ymax.toFixed(3);
  if (typeof budget === "number") {
    g.strokeStyle = "#d9443a"; g.setLineDash([6, 4]); g.lineWidth = 1.5;
    g.beginPath(); g.moveTo(L, Y(budget)); g.lineTo(W, Y(budget)); g.stroke(); g.setLineDash([]);
  }
}

function drawXY(cv, lanes, ego, traj, objects) {
  const g = ctx2d(cv);
  const W = cv.width, H = cv.height;
  g.fillStyle = "#0d1115"; g.fillRect(0, 0, W, H);
  let cx, cy, yaw = 0;
  if (ego && typeof ego.x === "number") { cx = ego.x; cy = ego.y; yaw = ego.yaw || 0; }
  else if (traj && traj.intended && traj.intended.length) { [cx, cy] = traj.intended[0]; }
  else return;
  const span = 120, k = W / span;                       // metres across the canvas
  const ox = cx + 0.3 * span * Math.cos(yaw), oy = cy + 0.3 * span * Math.sin(yaw);   // look ahead
  const P = (x, y) => [W / 2 + (x - ox) * k, H / 2 - (y - oy) * k];
  const line = (pts, color, width, dash) => {
    if (!Array.isArray(pts) || pts.length < 2) return;
    g.strokeStyle = color; g.lineWidth = width; g.setLineDash(dash || []); g.beginPath();
    pts.forEach((p, i) => { const [u, v] = P(p[0], p[1]); if (i) g.lineTo(u, v); else g.moveTo(u, v); });
    g.stroke(); g.setLineDash([]);
  };
  for (const lane of lanes || []) {
    const c = lane.kind === "shoulder" ? "#3a4754" : "#5b6a78";
    line(lane.left, c, 1); line(lane.right, c, 1);
  }
  let drawn = 0;
  for (const o of objects) {                      // [x, y, yaw, length, width, class], centre of the box
    if (!Array.isArray(o) || o.length < 5 || !o.slice(0, 5).every(x => typeof x === "number")) continue;
    const [u, v] = P(o[0], o[1]);
    if (u < -50 || u > W + 50 || v < -50 || v > H + 50) continue;
    g.save(); g.translate(u, v); g.rotate(-o[2]);
    g.fillStyle = o[5] === "PEDESTRIAN" ? "#e08a3c" : "#c9a227";
    g.fillRect(-o[3] / 2 * k, -o[4] / 2 * k, o[3] * k, o[4] * k); g.restore();
    drawn += 1;
  }
  cv.dataset.objects = String(drawn);
  if (traj) { line(traj.intended, "#4aa3df", 2.5); line(traj.failsafe, "#d9443a", 2.5, [5, 3]); }
  if (ego && typeof ego.x === "number") {
    const [u, v] = P(ego.x, ego.y);
    g.save(); g.translate(u, v); g.rotate(-yaw); g.fillStyle = "#e6e9ec";
    g.fillRect(-0.9 * k, -0.9 * k, 4.5 * k, 1.8 * k); g.restore();
  }
  g.fillStyle = "#8a949e"; g.font = "11px sans-serif";
  g.fillText("20 m", 8, H - 8); g.strokeStyle = "#8a949e"; g.beginPath(); g.moveTo(40, H - 12); g.lineTo(40 + 20 * k, H - 12); g.stroke();
}

function connect() {
  const conn = document.getElementById("conn");
  const es = new EventSource("events");
  es.addEventListener("open", () => { conn.dataset.state = "open"; conn.textContent = "live"; });
  es.addEventListener("error", () => { conn.dataset.state = "error"; conn.textContent = "reconnecting"; });
  es.addEventListener("fleet", ev => {
    let doc;
    try { doc = JSON.parse(ev.data); } catch (e) { console.warn("bad event", e); return; }
    render(doc);
  });
}
connect();
