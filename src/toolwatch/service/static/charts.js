"use strict";
// toolwatch dashboard charts, drawn with the vendored uPlot (vendor/uPlot.iife.min.js).
// Each chart records what it drew in data-* attributes of its element (point counts,
// the tick labels of its axes, the scale), which the browser tests read.
const Charts = (() => {
  const plots = {};
  const COLORS = { t2: "#1f5fa8", train: "#9aa5b1", limit: "#c62828", alarm: "#c62828",
    vb: "#a65e00", est: "#5b8f22", band: "rgba(91,143,34,0.18)" };

  function fmt(v) {
    if (v === null || v === undefined || !isFinite(v)) return "";
    const a = Math.abs(v);
    if (a !== 0 && (a >= 1e5 || a < 1e-3)) return v.toExponential(1);
    return String(+v.toPrecision(4));
  }

  // axis tick labels: formatted once, kept for the element's data-ticks-* attributes
  function ticks(store, key, names) {
    return (u, splits) => {
      const out = splits.map((s) => (names ? (names[s] !== undefined && Number.isInteger(s) ? names[s] : "") : fmt(s)));
      store[key] = out.filter((t) => t !== "");
      return out;
    };
  }

  function width(el) {
    return Math.max(320, Math.floor(el.clientWidth || el.parentElement.clientWidth || 800));
  }

  function mount(id, opts, data, el, store) {
    if (plots[id]) plots[id].destroy();
    el.textContent = "";
    opts.width = width(el);
    opts.legend = { live: false };
    opts.padding = [10, 30, 0, 0];
    opts.hooks = opts.hooks || {};
    (opts.hooks.draw = opts.hooks.draw || []).push(() => {
      for (const [k, v] of Object.entries(store)) el.dataset["ticks" + k] = JSON.stringify(v);
    });
    plots[id] = new uPlot(opts, data, el);
    return plots[id];
  }

  function points(color, size) {
    return { stroke: color, fill: color, width: 0, paths: () => null,
      points: { show: true, size: size || 7, stroke: color, fill: color } };
  }

  function positive(v) {
    return v === null || v === undefined || !(v > 0) ? null : v;
  }

  // VB entries at the segment nearest in time (the x axis is the segment number)
  function vbAtSegments(segs, entries) {
    const out = segs.map(() => null);
    if (!segs.length) return out;
    for (const w of entries) {
      if (w.time < segs[0].time || w.time > segs[segs.length - 1].time) continue;
      let best = 0;
      for (let i = 0; i < segs.length; i++) {
        if (Math.abs(segs[i].time - w.time) < Math.abs(segs[best].time - w.time)) best = i;
      }
      out[best] = w.vb_um;
    }
    return out;
  }

  // The control chart: T² of the monitored segments, the teach-in's own T² (grey, in the
  // shaded training part), the limit, the alarm points and measured VB on a right axis.
  function control(el, h, log) {
    const segs = h.segments;
    const store = {};
    const x = segs.map((s) => s.seq);
    const train = h.training_statistic || [];
    const t2 = segs.map((s) => (s.statistic === null ? null : s.statistic));
    const trained = segs.map((s) => (s.phase === "learning" && train[s.seq - 1] !== undefined ? train[s.seq - 1] : null));
    const limit = segs.map((s) => (s.limit !== null ? s.limit : h.limit));
    const alarm = segs.map((s) => (s.alarm ? s.statistic : null));
    const vb = vbAtSegments(segs, h.wear);
    const learning = segs.filter((s) => s.phase === "learning");
    const tr = (v) => (log ? positive(v) : v);
    el.dataset.points = String(t2.filter((v) => v !== null).length);
    el.dataset.segments = String(segs.length);
    el.dataset.alarms = String(alarm.filter((v) => v !== null).length);
    el.dataset.training = String(trained.filter((v) => v !== null).length);
    el.dataset.limit = h.limit === null || h.limit === undefined ? "" : String(h.limit);
    el.dataset.vb = String(vb.filter((v) => v !== null).length);
    el.dataset.scale = log ? "log" : "linear";
    if (!segs.length) {
      if (plots.chart) { plots.chart.destroy(); delete plots.chart; }
      el.textContent = "no segments yet";
      return;
    }
    const hasVb = vb.some((v) => v !== null);
    const series = [{ label: "segment" },
      { label: "T\u00b2", stroke: COLORS.t2, width: 1.5, scale: "y" },
      { label: "teach-in T\u00b2", stroke: COLORS.train, width: 1, scale: "y" },
      { label: "limit", stroke: COLORS.limit, width: 1.5, dash: [6, 4], scale: "y" },
      { label: "alarm", scale: "y", ...points(COLORS.alarm, 7) }];
    const data = [x, t2.map(tr), trained.map(tr), limit.map(tr), alarm.map(tr)];
    const axes = [
      { label: "segment", values: ticks(store, "x"), grid: { stroke: "#eee" } },
      { label: "T\u00b2" + (log ? " (log)" : ""), scale: "y", values: ticks(store, "y"),
        grid: { stroke: "#eee" }, size: 60 }];
    if (hasVb) {
      series.push({ label: "VB \u00b5m", scale: "vb", ...points(COLORS.vb, 8) });
      data.push(vb);
      axes.push({ label: "VB \u00b5m", scale: "vb", side: 1, values: ticks(store, "vb"), grid: { show: false } });
    }
    const shade = (u) => {
      if (!learning.length) return;
      const last = learning[learning.length - 1].seq;
      const x0 = u.valToPos(x[0], "x", true), x1 = u.valToPos(last + 0.5, "x", true);
      u.ctx.save();
      u.ctx.fillStyle = "rgba(74,111,165,0.10)";
      u.ctx.fillRect(x0, u.bbox.top, Math.max(1, x1 - x0), u.bbox.height);
      u.ctx.restore();
    };
    mount("chart", {
      height: 300, series, axes,
      scales: { x: { time: false }, y: log ? { distr: 3, log: 10 } : { range: (u, lo, hi) => [0, hi > 0 ? hi * 1.05 : 1] },
        vb: { range: (u, lo, hi) => [0, hi > 0 ? hi * 1.1 : 1] } },
      hooks: { drawClear: [shade] },
    }, data, el, store);
  }

  // The wear estimate: the estimate, its interval (a band where both bounds are finite),
  // the wear limit, measured VB and the wear alarms.
  function wear(el, h) {
    const segs = h.segments.filter((s) => s.wear_um !== null && s.wear_um !== undefined);
    const store = {};
    el.dataset.points = String(segs.length);
    el.dataset.alarms = String(segs.filter((s) => s.wear_alarm).length);
    const banded = segs.filter((s) => s.wear_lower_um !== null && s.wear_upper_um !== null);
    el.dataset.band = String(banded.length);
    el.dataset.limit = h.wear_estimate ? String(h.wear_estimate.limit_um) : "";
    if (!segs.length || !h.wear_estimate) {
      if (plots.wear) { plots.wear.destroy(); delete plots.wear; }
      return false;
    }
    const x = h.segments.map((s) => s.seq);
    const get = (k) => h.segments.map((s) => (s[k] === null || s[k] === undefined ? null : s[k]));
    const limitUm = h.wear_estimate.limit_um;
    const alarms = h.segments.map((s) => (s.wear_alarm ? s.wear_um : null));
    const vb = vbAtSegments(h.segments, h.wear);
    mount("wear", {
      height: 220,
      series: [{ label: "segment" },
        { label: "VB estimate", stroke: COLORS.est, width: 1.5 },
        { label: "upper", stroke: "rgba(91,143,34,0.5)", width: 0.5 },
        { label: "lower", stroke: "rgba(91,143,34,0.5)", width: 0.5 },
        { label: "wear limit", stroke: COLORS.limit, dash: [6, 4], width: 1.5 },
        { label: "measured VB", ...points(COLORS.vb, 8) },
        { label: "wear alarm", ...points(COLORS.alarm, 7) }],
      bands: [{ series: [2, 3], fill: COLORS.band }],
      axes: [{ label: "segment", values: ticks(store, "x"), grid: { stroke: "#eee" } },
        { label: "VB \u00b5m", values: ticks(store, "y"), grid: { stroke: "#eee" }, size: 60 }],
      scales: { x: { time: false } },
    }, [x, get("wear_um"), get("wear_upper_um"), get("wear_lower_um"), x.map(() => limitUm), vb, alarms], el, store);
    return true;
  }

  // The last segments' feature vectors, one line per segment: on a log axis when every
  // value is positive (NOFRF magnitudes), else on a linear one (signed statistics).
  function features(el, f) {
    const rows = f.segments.map((s) => s.features);
    const store = {};
    el.dataset.lines = String(rows.length);
    el.dataset.label = f.feature_set || "";
    if (!rows.length) {
      if (plots.features) { plots.features.destroy(); delete plots.features; }
      return;
    }
    const n = Math.max(...rows.map((r) => r.length));
    const log = rows.every((r) => r.every((v) => v > 0));
    el.dataset.scale = log ? "log" : "linear";
    const x = Array.from({ length: n }, (_, j) => j);
    const names = f.names && f.names.length === n && n <= 16 ? f.names : null;
    const series = [{ label: "feature" }];
    const data = [x];
    rows.forEach((r, i) => {
      const shade = Math.round(200 - 150 * (i + 1) / rows.length);
      series.push({ label: "seg " + f.segments[i].seq, stroke: "rgb(" + shade + "," + shade + ",220)", width: 1.2 });
      data.push(x.map((j) => (r[j] === undefined ? null : r[j])));
    });
    mount("features", {
      height: 220, series,
      axes: [{ label: names ? "feature" : "feature index", values: ticks(store, "x", names), grid: { stroke: "#eee" } },
        { label: log ? "value (log)" : "value", values: ticks(store, "y"), grid: { stroke: "#eee" }, size: 60 }],
      scales: { x: { time: false }, y: log ? { distr: 3, log: 10 } : {} },
    }, data, el, store);
  }

  function resize() {
    for (const [id, p] of Object.entries(plots)) {
      const el = document.getElementById(id);
      if (el) p.setSize({ width: width(el), height: p.height });
    }
  }

  return { control, wear, features, resize, fmt };
})();
