"use strict";
// toolwatch dashboard: read-only views of the service's JSON API, updated live from
// the Server-Sent Events stream (/api/v1/events).
const API = "/api/v1";
const SVG = "http://www.w3.org/2000/svg";
const state = { machine: null, tool: null, history: null };

async function getJSON(url) {
  const r = await fetch(url);
  if (!r.ok) throw new Error(url + ": HTTP " + r.status);
  return r.json();
}

function el(tag, attrs, parent) {
  const e = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}

async function loadTools() {
  const machines = await getJSON(API + "/machines");
  const list = document.getElementById("tools");
  list.textContent = "";
  for (const m of machines) {
    const seen = new Set();
    for (const life of m.lives) {
      if (seen.has(life.tool)) continue;
      seen.add(life.tool);
      const li = document.createElement("li");
      const b = document.createElement("button");
      b.textContent = m.machine + " / " + life.tool + " (" + life.phase + ")";
      b.dataset.machine = m.machine;
      b.dataset.tool = life.tool;
      b.id = "tool-" + m.machine + "-" + life.tool;
      if (m.machine === state.machine && life.tool === state.tool) b.classList.add("selected");
      b.onclick = () => select(m.machine, life.tool);
      li.appendChild(b);
      list.appendChild(li);
    }
  }
}

async function select(machine, tool) {
  state.machine = machine;
  state.tool = tool;
  for (const b of document.querySelectorAll("#tools button")) {
    b.classList.toggle("selected", b.dataset.machine === machine && b.dataset.tool === tool);
  }
  await refresh();
}

// Events come in bursts; refreshes run one at a time and a refresh asked for while one
// is under way runs once more after it, so the chart never ends on an older answer.
let refreshing = null;
let refreshAgain = false;

function refresh() {
  if (refreshing) {
    refreshAgain = true;
    return refreshing;
  }
  refreshing = (async () => {
    do {
      refreshAgain = false;
      await refreshOnce();
    } while (refreshAgain);
  })().finally(() => { refreshing = null; });
  return refreshing;
}

async function refreshOnce() {
  if (!state.machine) return;
  const base = API + "/machines/" + encodeURIComponent(state.machine) + "/tools/" +
    encodeURIComponent(state.tool);
  const [history, features] = await Promise.all([
    getJSON(base + "/history"), getJSON(base + "/features?last=5")]);
  state.history = history;
  document.getElementById("title").textContent =
    state.machine + " / " + state.tool + " / " + history.operation + " (life " + history.life + ")";
  const segs = history.segments;
  const last = segs.length ? segs[segs.length - 1] : null;
  let status = history.phase + ", " + history.n_segments + " segments";
  if (last && last.statistic !== null) {
    status += "; last T\u00b2 " + last.statistic.toPrecision(4) + ", limit " +
      last.limit.toPrecision(4) + ", run " + last.run + (last.alarm ? ", ALARM" : "");
  }
  if (last && last.wear_um !== null && last.wear_um !== undefined) {
    status += "; VB estimate " + last.wear_um.toFixed(0) + " \u00b5m [" + bound(last.wear_lower_um) +
      ", " + bound(last.wear_upper_um) + "]" + (last.wear_alarm ? ", WEAR ALARM" : "");
  }
  document.getElementById("status").textContent = status;
  drawChart(history);
  drawWear(history);
  drawFeatures(features);
}

function scale(lo, hi, a, b) {
  const span = hi - lo || 1;
  return (v) => a + (v - lo) / span * (b - a);
}

function drawChart(h) {
  const svg = document.getElementById("chart");
  svg.textContent = "";
  const segs = h.segments;
  svg.dataset.points = String(segs.filter((s) => s.statistic !== null).length);
  svg.dataset.segments = String(segs.length);
  svg.dataset.alarms = String(segs.filter((s) => s.alarm).length);
  if (!segs.length) return;
  const W = 800, H = 300, L = 50, R = 50, T = 10, B = 25;
  const x = scale(segs[0].seq, segs[segs.length - 1].seq, L, W - R);
  const vals = segs.filter((s) => s.statistic !== null).flatMap((s) => [s.statistic, s.limit]);
  const y = scale(0, vals.length ? Math.max(...vals) * 1.05 : 1, H - B, T);
  const learning = segs.filter((s) => s.phase === "learning");
  if (learning.length) {
    el("rect", { class: "learning", x: L, y: T, height: H - B - T,
      width: Math.max(1, x(learning[learning.length - 1].seq) - L) }, svg);
  }
  el("line", { class: "axis", x1: L, y1: H - B, x2: W - R, y2: H - B }, svg);
  el("line", { class: "axis", x1: L, y1: T, x2: L, y2: H - B }, svg);
  const t = el("text", { class: "label", x: 2, y: T + 10 }, svg);
  t.textContent = "T\u00b2";
  const scored = segs.filter((s) => s.statistic !== null);
  if (scored.length) {
    el("polyline", { class: "t2", points: scored.map((s) => x(s.seq) + "," + y(s.statistic)).join(" ") }, svg);
    el("polyline", { class: "ucl", fill: "none", points: scored.map((s) => x(s.seq) + "," + y(s.limit)).join(" ") }, svg);
    for (const s of scored.filter((s) => s.alarm)) {
      el("circle", { class: "alarm-pt", cx: x(s.seq), cy: y(s.statistic), r: 3 }, svg);
    }
  }
  if (h.wear.length) {
    const t0 = segs[0].time, t1 = segs[segs.length - 1].time;
    const xt = scale(t0, t1, L, W - R);
    const yv = scale(0, Math.max(...h.wear.map((w) => w.vb_um)) * 1.05, H - B, T);
    el("polyline", { class: "vb", points: h.wear.map((w) => xt(w.time) + "," + yv(w.vb_um)).join(" ") }, svg);
    const lv = el("text", { class: "label", x: W - R + 4, y: T + 10 }, svg);
    lv.textContent = "VB \u00b5m";
  }
}

function bound(v) {
  return v === null || v === undefined ? "unbounded" : v.toFixed(0);
}

// The wear estimate of each scored segment (a line), its prediction interval (a band,
// where both bounds are finite), the wear limit (dashed) and the measured VB (dots).
function drawWear(h) {
  const svg = document.getElementById("wear");
  svg.textContent = "";
  const segs = h.segments.filter((s) => s.wear_um !== null && s.wear_um !== undefined);
  svg.dataset.points = String(segs.length);
  svg.dataset.alarms = String(segs.filter((s) => s.wear_alarm).length);
  if (!segs.length || !h.wear_estimate) return;
  const W = 800, H = 200, L = 50, R = 50, T = 10, B = 20;
  const all = h.segments;
  const x = scale(all[0].seq, all[all.length - 1].seq, L, W - R);
  const limit = h.wear_estimate.limit_um;
  const vals = segs.flatMap((s) => [s.wear_um, s.wear_lower_um, s.wear_upper_um])
    .filter((v) => v !== null).concat([limit], h.wear.map((w) => w.vb_um));
  const y = scale(Math.min(0, ...vals), Math.max(...vals) * 1.05, H - B, T);
  el("line", { class: "axis", x1: L, y1: H - B, x2: W - R, y2: H - B }, svg);
  el("line", { class: "axis", x1: L, y1: T, x2: L, y2: H - B }, svg);
  const t = el("text", { class: "label", x: 2, y: T + 10 }, svg);
  t.textContent = "VB \u00b5m";
  const banded = segs.filter((s) => s.wear_lower_um !== null && s.wear_upper_um !== null);
  if (banded.length) {
    const upper = banded.map((s) => x(s.seq) + "," + y(s.wear_upper_um));
    const lower = banded.map((s) => x(s.seq) + "," + y(s.wear_lower_um)).reverse();
    el("polygon", { class: "wear-band", points: upper.concat(lower).join(" ") }, svg);
  }
  el("polyline", { class: "wear-est", points: segs.map((s) => x(s.seq) + "," + y(s.wear_um)).join(" ") }, svg);
  el("line", { class: "wear-limit", x1: L, y1: y(limit), x2: W - R, y2: y(limit) }, svg);
  for (const s of segs.filter((s) => s.wear_alarm)) {
    el("circle", { class: "alarm-pt", cx: x(s.seq), cy: y(s.wear_um), r: 3 }, svg);
  }
  const t0 = all[0].time, t1 = all[all.length - 1].time;
  const xt = scale(t0, t1, L, W - R);
  for (const w of h.wear.filter((w) => w.time >= t0 && w.time <= t1)) {
    el("circle", { class: "vb-pt", cx: xt(w.time), cy: y(w.vb_um), r: 3 }, svg);
  }
}

function drawFeatures(f) {
  const svg = document.getElementById("features");
  svg.textContent = "";
  const rows = f.segments.map((s) => s.features);
  svg.dataset.lines = String(rows.length);
  if (!rows.length) return;
  const W = 800, H = 200, L = 50, R = 10, T = 10, B = 20;
  const n = rows[0].length;
  const x = scale(0, Math.max(1, n - 1), L, W - R);
  const mags = rows.flat().map((v) => Math.log10(Math.abs(v) + 1e-300));
  const y = scale(Math.min(...mags), Math.max(...mags), H - B, T);
  rows.forEach((r, i) => {
    const shade = Math.round(200 - 150 * (i + 1) / rows.length);
    el("polyline", { fill: "none", stroke: "rgb(" + shade + "," + shade + ",220)",
      points: r.map((v, j) => x(j) + "," + y(Math.log10(Math.abs(v) + 1e-300))).join(" ") }, svg);
  });
  const t = el("text", { class: "label", x: 2, y: T + 10 }, svg);
  t.textContent = "log10";
}

async function loadAlarms() {
  const [chart, wear] = await Promise.all([
    getJSON(API + "/alarms?limit=50"), getJSON(API + "/alarms?limit=50&kind=wear")]);
  const rows = chart.concat(wear).sort((a, b) => b.time - a.time);
  const body = document.querySelector("#alarms tbody");
  body.textContent = "";
  for (const a of rows) {
    const tr = document.createElement("tr");
    const what = a.kind === "wear" ? "VB \u2265 " + a.limit.toFixed(0) : a.statistic.toPrecision(4);
    for (const v of [new Date(a.time * 1000).toISOString().slice(0, 19), a.machine, a.tool,
      a.segment_id, what]) {
      const td = document.createElement("td");
      td.textContent = v;
      tr.appendChild(td);
    }
    body.appendChild(tr);
  }
  const alarmed = new Set(rows.map((a) => a.machine + "/" + a.tool));
  for (const b of document.querySelectorAll("#tools button")) {
    b.classList.toggle("alarm", alarmed.has(b.dataset.machine + "/" + b.dataset.tool));
  }
}

function connect() {
  const live = document.getElementById("live");
  const source = new EventSource(API + "/events");
  source.onopen = () => { live.textContent = "live"; live.className = "live on"; };
  source.onerror = () => { live.textContent = "offline"; live.className = "live off"; };
  source.addEventListener("segment", (e) => {
    const ev = JSON.parse(e.data);
    if (ev.machine === state.machine && ev.tool === state.tool) refresh();
    if (!document.getElementById("tool-" + ev.machine + "-" + ev.tool)) loadTools();
  });
  source.addEventListener("alarm", () => loadAlarms());
  source.addEventListener("wear_alarm", () => loadAlarms());
  source.addEventListener("life", () => { loadTools(); refresh(); });
  source.addEventListener("wear", (e) => {
    const ev = JSON.parse(e.data);
    if (ev.machine === state.machine && ev.tool === state.tool) refresh();
  });
}

loadTools().then(loadAlarms);
connect();
