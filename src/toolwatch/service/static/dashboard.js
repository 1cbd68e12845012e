"use strict";
// toolwatch dashboard: a tile per machine and tool with its state, the selected tool's
// charts, the alarm list with acknowledgements, tool change and exports. Reads the
// service's JSON API and follows the Server-Sent Events stream (/api/v1/events); writes
// (acknowledge, tool change) send the operator token entered in the header.
const API = "/api/v1";
const TOKEN_KEY = "toolwatch-token";
const WORDS = { learning: "learning", ok: "OK", warning: "warning", alarm: "ALARM",
  acknowledged: "acknowledged", failed: "failed", retired: "retired" };
const REASONS = { worn: "worn", broken: "broken", false_alarm: "false alarm", other: "other" };
const state = { machine: null, tool: null, history: null, tiles: [], ack: null };

function token() {
  return sessionStorage.getItem(TOKEN_KEY) || "";
}

function headers(extra) {
  const h = Object.assign({}, extra || {});
  if (token()) h.Authorization = "Bearer " + token();
  return h;
}

async function request(url, options) {
  const r = await fetch(url, Object.assign({}, options, { headers: headers((options || {}).headers) }));
  if (!r.ok) {
    let detail = "HTTP " + r.status;
    try { detail = (await r.json()).detail || detail; } catch (e) { /* not JSON */ }
    const err = new Error(detail);
    err.status = r.status;
    throw err;
  }
  return r;
}

async function getJSON(url) {
  return (await request(url)).json();
}

function text(tag, value, cls) {
  const e = document.createElement(tag);
  e.textContent = value;
  if (cls) e.className = cls;
  return e;
}

function toolBase(machine, tool) {
  return API + "/machines/" + encodeURIComponent(machine) + "/tools/" + encodeURIComponent(tool);
}

// ------------------------------------------------------------------ tiles
function tileInfo(t) {
  if (t.state === "failed") return t.error || "teach-in failed";
  const last = t.last;
  if (t.state === "learning") return "teach-in, " + t.n_segments + " segments";
  if (!last || last.statistic === null) return t.operation + ", " + t.n_segments + " segments";
  let s = "T\u00b2 " + Charts.fmt(last.statistic) + " / limit " + Charts.fmt(last.limit);
  if (last.run) s += ", run " + last.run + (t.run_length ? " of " + t.run_length : "");
  return s;
}

async function loadTiles() {
  const tiles = await getJSON(API + "/tools");
  state.tiles = tiles;
  const box = document.getElementById("tiles");
  box.textContent = "";
  box.dataset.count = String(tiles.length);
  document.getElementById("tiles-empty").hidden = tiles.length > 0;
  for (const t of tiles) {
    const b = document.createElement("button");
    b.type = "button";
    b.className = "tile";
    b.id = "tool-" + t.machine + "-" + t.tool;
    b.dataset.machine = t.machine;
    b.dataset.tool = t.tool;
    b.dataset.state = t.state;
    b.title = t.machine + " / " + t.tool + " (" + t.operation + "): " + (WORDS[t.state] || t.state);
    b.appendChild(text("span", t.machine + " / " + t.tool, "name"));
    b.appendChild(text("span", WORDS[t.state] || t.state, "word"));
    b.appendChild(text("span", tileInfo(t), "info"));
    if (t.machine === state.machine && t.tool === state.tool) b.classList.add("selected");
    b.onclick = () => select(t.machine, t.tool);
    box.appendChild(b);
  }
  if (!state.machine && tiles.length) await select(tiles[0].machine, tiles[0].tool);
  else updateHead();
}

function currentTile() {
  return state.tiles.find((t) => t.machine === state.machine && t.tool === state.tool);
}

function updateHead() {
  const t = currentTile();
  const el = document.getElementById("state");
  el.dataset.state = t ? t.state : "none";
  el.textContent = t ? (WORDS[t.state] || t.state) : "";
  const err = document.getElementById("error");
  err.hidden = !(t && t.error);
  err.textContent = t && t.error ? "Teach-in failed: " + t.error : "";
}

async function select(machine, tool) {
  state.machine = machine;
  state.tool = tool;
  for (const b of document.querySelectorAll("#tiles .tile")) {
    b.classList.toggle("selected", b.dataset.machine === machine && b.dataset.tool === tool);
  }
  for (const id of ["change-tool", "export-csv", "export-parquet", "export-alarms"]) {
    document.getElementById(id).disabled = false;
  }
  message("");
  updateHead();
  await refresh();
}

// ------------------------------------------------------------------ detail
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
      try {
        await refreshOnce();
      } catch (e) {
        document.getElementById("status").textContent = "could not load: " + e.message;
      }
    } while (refreshAgain);
  })().finally(() => { refreshing = null; });
  return refreshing;
}

function recordText(rec) {
  if (!rec) return "";
  let s = "Alarm record: " + rec.alarms + " alarm(s), " + rec.acknowledged + " acknowledged, " +
    rec.false_alarms + " false in " + rec.in_control_segments + " in-control segments";
  if (rec.observed_arl0 !== null) s += " (observed ARL0 " + Charts.fmt(rec.observed_arl0) + ")";
  else if (rec.observed_arl0_lower !== null) s += " (so far ARL0 \u2265 " + Charts.fmt(rec.observed_arl0_lower) + " at 95 %)";
  if (rec.reported_arl0 && rec.reported_arl0.plugin !== null) {
    s += "; reported ARL0 " + Charts.fmt(rec.reported_arl0.plugin);
  }
  return s;
}

function bound(v) {
  return v === null || v === undefined ? "unbounded" : v.toFixed(0);
}

async function refreshOnce() {
  if (!state.machine) return;
  const base = toolBase(state.machine, state.tool);
  const [history, features] = await Promise.all([
    getJSON(base + "/history"), getJSON(base + "/features?last=5")]);
  state.history = history;
  document.getElementById("title").textContent = state.machine + " / " + state.tool + " / " +
    history.operation + " (life " + history.life + ")";
  const segs = history.segments;
  const last = segs.length ? segs[segs.length - 1] : null;
  let status = history.phase + ", " + history.n_segments + " segments";
  if (last && last.statistic !== null) {
    status += "; last T\u00b2 " + last.statistic.toPrecision(4) + ", limit " +
      last.limit.toPrecision(4) + ", run " + last.run +
      (history.run_length ? " of " + history.run_length : "") + (last.alarm ? ", ALARM" : "");
  }
  if (last && last.wear_um !== null && last.wear_um !== undefined) {
    status += "; VB estimate " + last.wear_um.toFixed(0) + " \u00b5m [" + bound(last.wear_lower_um) +
      ", " + bound(last.wear_upper_um) + "]" + (last.wear_alarm ? ", WEAR ALARM" : "");
  }
  document.getElementById("status").textContent = status;
  const rec = history.alarm_record;
  document.getElementById("record").textContent =
    rec && (rec.in_control_segments || rec.alarms) ? recordText(rec) : "";
  if (history.status) {
    const t = currentTile();
    if (t) { t.state = history.status; t.error = history.error; }
    updateHead();
  }
  draw();
  document.getElementById("wear-figure").hidden = !Charts.wear(document.getElementById("wear"), history);
  const panel = document.getElementById("features");
  Charts.features(panel, features);
  document.getElementById("features-caption").textContent = "Features of the last segments: " +
    (features.feature_set || "features") + (panel.dataset.scale === "log" ? " (log scale)" : "");
}

function draw() {
  if (!state.history) return;
  Charts.control(document.getElementById("chart"), state.history,
    document.getElementById("log-scale").checked);
}

// ------------------------------------------------------------------ alarms
async function loadAlarms() {
  const [chart, wear] = await Promise.all([
    getJSON(API + "/alarms?limit=50"), getJSON(API + "/alarms?limit=50&kind=wear")]);
  const rows = chart.concat(wear).sort((a, b) => b.time - a.time);
  const body = document.querySelector("#alarms tbody");
  body.textContent = "";
  for (const a of rows) {
    const tr = document.createElement("tr");
    tr.id = "alarm-" + a.kind + "-" + a.id;
    tr.className = a.ack_reason ? "done" : "open";
    const what = a.kind === "wear" ? "VB " + a.wear_um.toFixed(0) : Charts.fmt(a.statistic);
    for (const v of [new Date(a.time * 1000).toISOString().slice(5, 19).replace("T", " "),
      a.machine + " / " + a.tool, a.segment_id, what]) {
      const td = text("td", v);
      td.title = v;
      tr.appendChild(td);
    }
    const td = document.createElement("td");
    td.className = "ack";
    if (a.ack_reason) {
      const when = new Date(a.ack_time * 1000).toISOString().slice(11, 16);
      td.textContent = (REASONS[a.ack_reason] || a.ack_reason) + ", " + a.ack_by + " " + when +
        (a.ack_note ? ": " + a.ack_note : "");
      td.title = td.textContent;
    } else {
      const b = text("button", "Acknowledge\u2026");
      b.type = "button";
      b.className = "ack-button";
      b.onclick = () => openAck(a);
      td.appendChild(b);
    }
    tr.appendChild(td);
    body.appendChild(tr);
  }
}

function openAck(a) {
  state.ack = a;
  document.getElementById("ack-title").textContent = "Acknowledge " + (a.kind === "wear" ? "wear " : "") +
    "alarm of " + a.machine + " / " + a.tool + " at segment " + a.segment_id;
  document.getElementById("ack-error").textContent = "";
  document.getElementById("ack-reason").value = "";
  document.getElementById("ack-dialog").showModal();
}

async function submitAck(ev) {
  ev.preventDefault();
  const a = state.ack;
  const err = document.getElementById("ack-error");
  const body = { reason: document.getElementById("ack-reason").value,
    by: document.getElementById("ack-by").value, kind: a.kind,
    note: document.getElementById("ack-note").value || null };
  if (!token()) { err.textContent = "enter the operator token (header) first"; return; }
  try {
    await request(API + "/machines/" + encodeURIComponent(a.machine) + "/alarms/" + a.id + "/ack",
      { method: "POST", body: JSON.stringify(body), headers: { "Content-Type": "application/json" } });
  } catch (e) {
    err.textContent = e.message;
    return;
  }
  document.getElementById("ack-dialog").close();
  document.getElementById("ack-note").value = "";
  message("alarm acknowledged (" + (REASONS[body.reason] || body.reason) + ")");
  await Promise.all([loadAlarms(), loadTiles()]);
  await refresh();
}

// ------------------------------------------------------------------ tool change, export
function openChange() {
  document.getElementById("change-title").textContent = "Tool change: " + state.machine + " / " + state.tool;
  document.getElementById("change-error").textContent = "";
  document.getElementById("change-dialog").showModal();
}

async function submitChange(ev) {
  ev.preventDefault();
  const err = document.getElementById("change-error");
  if (!token()) { err.textContent = "enter the operator token (header) first"; return; }
  try {
    await request(toolBase(state.machine, state.tool) + "/change", { method: "POST" });
  } catch (e) {
    err.textContent = e.message;
    return;
  }
  document.getElementById("change-dialog").close();
  message("tool changed: a new life of " + state.tool + " started");
  await loadTiles();
  await refresh();
}

async function download(what, format) {
  const h = state.history;
  const url = toolBase(state.machine, state.tool) + "/export?what=" + what + "&format=" + format +
    (h ? "&life=" + h.life : "");
  try {
    const r = await request(url);
    const name = (r.headers.get("content-disposition") || "").match(/filename="([^"]+)"/);
    const a = document.createElement("a");
    a.href = URL.createObjectURL(await r.blob());
    a.download = name ? name[1] : what + "." + format;
    document.body.appendChild(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(a.href), 10000);
    message("exported " + a.download);
  } catch (e) {
    message("export failed: " + e.message);
  }
}

function message(s) {
  document.getElementById("action-message").textContent = s;
}

// ------------------------------------------------------------------ live updates
function connect() {
  const live = document.getElementById("live");
  const url = API + "/events" + (token() ? "?access_token=" + encodeURIComponent(token()) : "");
  const source = new EventSource(url);
  source.onopen = () => { live.textContent = "live"; live.className = "live on"; };
  source.onerror = () => { live.textContent = "offline"; live.className = "live off"; };
  source.addEventListener("segment", (e) => {
    const ev = JSON.parse(e.data);
    if (ev.machine === state.machine && ev.tool === state.tool) refresh();
    scheduleTiles();
  });
  source.addEventListener("alarm", () => { loadAlarms(); scheduleTiles(); });
  source.addEventListener("wear_alarm", () => { loadAlarms(); scheduleTiles(); });
  source.addEventListener("life", () => { scheduleTiles(); refresh(); });
  source.addEventListener("ack", () => { loadAlarms(); scheduleTiles(); refresh(); });
  source.addEventListener("wear", (e) => {
    const ev = JSON.parse(e.data);
    if (ev.machine === state.machine && ev.tool === state.tool) refresh();
  });
  return source;
}

// tiles follow the events, at most one reload per half second
let tilesTimer = null;
function scheduleTiles() {
  if (tilesTimer) return;
  tilesTimer = setTimeout(() => { tilesTimer = null; loadTiles().catch(() => {}); }, 500);
}

function init() {
  const input = document.getElementById("token");
  input.value = token();
  let source = null;
  input.onchange = () => {
    sessionStorage.setItem(TOKEN_KEY, input.value.trim());
    if (source) source.close();
    source = connect();
    load();  // reads may need the token (toolwatch serve --read-auth)
  };
  document.getElementById("log-scale").onchange = draw;
  document.getElementById("ack-form").onsubmit = submitAck;
  document.getElementById("ack-cancel").onclick = () => document.getElementById("ack-dialog").close();
  document.getElementById("change-tool").onclick = openChange;
  document.getElementById("change-form").onsubmit = submitChange;
  document.getElementById("change-cancel").onclick = () => document.getElementById("change-dialog").close();
  document.getElementById("export-csv").onclick = () => download("history", "csv");
  document.getElementById("export-parquet").onclick = () => download("history", "parquet");
  document.getElementById("export-alarms").onclick = () => download("alarms", "csv");
  window.addEventListener("resize", () => Charts.resize());
  // acknowledgements made through another replica may not reach this page's event
  // stream (the stream relays the database's new segments, alarms and lives): reload
  // tiles and alarms every 15 s
  setInterval(() => { loadTiles().catch(() => {}); loadAlarms().catch(() => {}); }, 15000);
  load();
  source = connect();
}

function load() {
  return loadTiles().then(loadAlarms).then(refresh).catch((e) => {
    document.getElementById("status").textContent = "could not load: " + e.message;
  });
}

init();
