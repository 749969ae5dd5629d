// The QFT studio's page: the shaping view (Nichols chart, G by elements, readouts computed here)
// and the store view. The numbers that are saved or reported are computed by the server.
"use strict";

const $ = (id) => document.getElementById(id);
const S = { problem: null, G: [], F: [], offsetDb: 0, undo: [], redo: [], boundSpec: "combined", lastDrawMs: null,
  bands: null, job: null };
const COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
  "#bcbd22", "#17becf", "#393b79", "#637939"];
const FIELDS = { gain: ["k"], integrator: ["n"], real_zero: ["w"], real_pole: ["w"],
  complex_zero: ["wn", "zeta"], complex_pole: ["wn", "zeta"], lead: ["w", "phi_deg"], lag: ["w", "phi_deg"] };
const DEFAULTS = { gain: { k: 1 }, integrator: { n: 1 }, real_zero: { w: 10 }, real_pole: { w: 100 },
  complex_zero: { wn: 10, zeta: 0.7 }, complex_pole: { wn: 100, zeta: 0.7 }, lead: { w: 20, phi_deg: 30 },
  lag: { w: 1, phi_deg: 20 } };

async function api(path, body, method) {
  const opt = body === undefined ? { method: method || "GET" } : { method: "POST", headers: { "Content-Type": "application/json" },
    body: JSON.stringify(body) };
  const r = await fetch(path, opt);
  const data = await r.json();
  if (!r.ok) throw new Error(data.detail ? JSON.stringify(data.detail) : r.statusText);
  return data;
}
function status(text) { $("status").textContent = text; }

// --- complex frequency responses of the elements (Bode form, 1 at s = 0 except the gain) ---
function elementResponse(e, w) {  // [re, im] of one element at omega w
  switch (e.kind) {
    case "gain": return [e.k, 0];
    case "integrator": {  // (j w)^-n
      const mag = Math.pow(w, -e.n), ph = -e.n * Math.PI / 2;
      return [mag * Math.cos(ph), mag * Math.sin(ph)];
    }
    case "real_zero": return [1, w / e.w];
    case "real_pole": return cdiv([1, 0], [1, w / e.w]);
    case "complex_zero": return [1 - (w * w) / (e.wn * e.wn), 2 * e.zeta * w / e.wn];
    case "complex_pole": return cdiv([1, 0], [1 - (w * w) / (e.wn * e.wn), 2 * e.zeta * w / e.wn]);
    case "lead": case "lag": {
      const [wz, wp] = leadCorners(e), r = cdiv([1, w / wz], [1, w / wp]);
      return e.kind === "lead" ? r : cdiv([1, 0], r);
    }
  }
  throw new Error("unknown element " + e.kind);
}
// a lead block's zero and pole corners (rad/s): the largest phase phi_deg at w
function leadCorners(e) {
  const sn = Math.sin(e.phi_deg * Math.PI / 180), a = (1 + sn) / (1 - sn);
  return [e.w / Math.sqrt(a), e.w * Math.sqrt(a)];
}
function cmul(a, b) { return [a[0] * b[0] - a[1] * b[1], a[0] * b[1] + a[1] * b[0]]; }
function cdiv(a, b) { const d = b[0] * b[0] + b[1] * b[1]; return [(a[0] * b[0] + a[1] * b[1]) / d, (a[1] * b[0] - a[0] * b[1]) / d]; }
// continuous phase (deg) of one element: sums to the unwrapped phase of G
function elementPhase(e, w) {
  const r = elementResponse(e, w);
  switch (e.kind) {
    case "gain": return e.k < 0 ? -180 : 0;
    case "integrator": return -90 * e.n;
    case "real_zero": return Math.atan2(r[1], r[0]) * 180 / Math.PI;
    case "real_pole": return Math.atan2(r[1], r[0]) * 180 / Math.PI;
    case "complex_zero": return Math.atan2(2 * e.zeta * w / e.wn, 1 - (w * w) / (e.wn * e.wn)) * 180 / Math.PI;
    case "complex_pole": return -Math.atan2(2 * e.zeta * w / e.wn, 1 - (w * w) / (e.wn * e.wn)) * 180 / Math.PI;
    case "lead": case "lag": {
      const [wz, wp] = leadCorners(e), ph = (Math.atan(w / wz) - Math.atan(w / wp)) * 180 / Math.PI;
      return e.kind === "lead" ? ph : -ph;
    }
  }
  return 0;
}
// the G the page edits: its elements with the gain offset applied to the first gain element
function effectiveG() {
  const f = Math.pow(10, S.offsetDb / 20);
  let done = false;
  const out = S.G.map((e) => { if (e.kind === "gain" && !done) { done = true; return { ...e, k: e.k * f }; } return { ...e }; });
  if (!done) out.unshift({ kind: "gain", k: f });
  return out;
}
function responseOf(elements, w) { return elements.reduce((acc, e) => cmul(acc, elementResponse(e, w)), [1, 0]); }

// --- readouts: the margin of L0 = G P0 to each bound, exactly as Bounds.violation_db ---
function violationDb(re, im, iv, phases) {
  let ph = Math.atan2(im, re) * 180 / Math.PI;
  if (ph >= 0) ph -= 360;
  const gdb = 20 * Math.log10(Math.hypot(re, im));
  const step = phases[1] - phases[0];
  let j = Math.floor((ph - phases[0]) / step);
  j = Math.min(Math.max(j, 0), phases.length - 2);
  let out = -Infinity;
  for (const jj of [j, j + 1]) {
    for (const [lo, hi] of iv[jj]) {
      const d = Math.min(gdb - (lo === null ? -Infinity : lo), (hi === null ? Infinity : hi) - gdb);
      if (d > out) out = d;
    }
  }
  return out;
}
function readouts() {
  const P = S.problem, G = effectiveG(), out = {};
  const loops = P.omegas_rad_s.map((w, i) => cmul(responseOf(G, w), [P.nominal.design.re[i], P.nominal.design.im[i]]));
  for (const spec of P.specs) {
    out[spec] = loops.map((L, i) => { const v = violationDb(L[0], L[1], P.intervals[spec][i], P.phases_deg); return v === -Infinity ? null : -v; });
  }
  return out;
}

// --- the chart ---
function nicholsGrid() {
  const traces = [];
  for (const mdb of [-20, -12, -6, -3, -1, 0, 1, 2.3, 3, 6, 12]) {
    const m = Math.pow(10, mdb / 20), x = [], y = [];
    for (let k = 1; k < 720; k++) {  // T = m e^{j th}, L = T / (1 - T)
      const th = -Math.PI + (2 * Math.PI * k) / 720;
      const T = [m * Math.cos(th), m * Math.sin(th)];
      const L = cdiv(T, [1 - T[0], -T[1]]);
      let ph = Math.atan2(L[1], L[0]) * 180 / Math.PI; if (ph > 0) ph -= 360;
      x.push(ph); y.push(20 * Math.log10(Math.hypot(L[0], L[1])));
    }
    const order = x.map((v, i) => i).sort((a, b) => x[a] - x[b]);
    traces.push({ x: order.map((i) => x[i]), y: order.map((i) => y[i]), mode: "lines", hoverinfo: "skip",
      line: { color: "#ccc", width: 1, dash: mdb === 0 ? "solid" : "dot" }, name: `|T| ${mdb} dB`, showlegend: false });
  }
  return traces;
}
function loopTraces() {
  const P = S.problem, G = effectiveG(), d = P.nominal.dense;
  const x = [], y = [];
  d.omega_rad_s.forEach((w, i) => {
    const g = responseOf(G, w);
    const ph = d.phase_deg[i] + G.reduce((a, e) => a + elementPhase(e, w), 0);
    x.push(ph); y.push(d.mag_db[i] + 20 * Math.log10(Math.hypot(g[0], g[1])));
  });
  const mx = [], my = [];
  P.omegas_rad_s.forEach((w, i) => {
    const g = responseOf(G, w);
    mx.push(P.nominal.design.phase_deg[i] + G.reduce((a, e) => a + elementPhase(e, w), 0));
    my.push(P.nominal.design.mag_db[i] + 20 * Math.log10(Math.hypot(g[0], g[1])));
  });
  const el = elementMarkers(G);
  return [{ x, y, mode: "lines", name: "L0 = G P0", line: { color: "#000", width: 2 } },
    { x: el.map((m) => m.x), y: el.map((m) => m.y), mode: "markers", name: "G's elements", hoverinfo: "text",
      text: el.map((m) => `${m.e.kind} at ${m.w.toPrecision(4)} rad/s: drag along the loop`),
      marker: { size: 11, symbol: el.map((m) => PZ_SYMBOL[m.e.kind]), color: "#333", line: { color: "#333", width: 2 } } },
    { x: mx, y: my, mode: "markers", name: "design ω", text: P.omegas_rad_s.map((w) => `ω = ${w} rad/s`),
      marker: { size: 10, color: P.omegas_rad_s.map((_, i) => COLORS[i % COLORS.length]), line: { color: "#000", width: 1 } } }];
}
// the loop at any frequency: P0 interpolated in log frequency on its dense grid, times G
function loopAt(G, w) {
  const d = S.problem.nominal.dense, ws = d.omega_rad_s, n = ws.length;
  const lw = Math.log(Math.min(Math.max(w, ws[0]), ws[n - 1]));
  let i = 0;
  while (i < n - 2 && Math.log(ws[i + 1]) < lw) i++;
  const f = (lw - Math.log(ws[i])) / (Math.log(ws[i + 1]) - Math.log(ws[i]));
  const g = responseOf(G, w);
  return [d.phase_deg[i] + f * (d.phase_deg[i + 1] - d.phase_deg[i]) + G.reduce((a, e) => a + elementPhase(e, w), 0),
    d.mag_db[i] + f * (d.mag_db[i + 1] - d.mag_db[i]) + 20 * Math.log10(Math.hypot(g[0], g[1]))];
}
function cornerOf(e) {
  if (e.kind === "real_zero" || e.kind === "real_pole") return Math.abs(e.w);
  if (e.kind === "complex_zero" || e.kind === "complex_pole") return e.wn;
  if (e.kind === "lead" || e.kind === "lag") return e.w;
  return null;
}
// a marker on the loop at each element's corner frequency (G's index i of S.G)
function elementMarkers(G) {
  const out = [];
  S.G.forEach((e, i) => {
    const w = cornerOf(e);
    if (w === null) return;
    const [x, y] = loopAt(G, w);
    out.push({ i, e, w, x, y });
  });
  return out;
}
function nicholsPixel(x, y) {
  const fg = $("nichols-fg"), fl = fg._fullLayout, r = fg.getBoundingClientRect();
  return { x: r.left + fl.xaxis._offset + fl.xaxis.l2p(x), y: r.top + fl.yaxis._offset + fl.yaxis.l2p(y) };
}
function elementPixel(i) {  // page coordinates of G's element i on the Nichols chart (tests, the drag)
  const m = elementMarkers(effectiveG()).find((q) => q.i === i);
  return nicholsPixel(m.x, m.y);
}
function installElementDrag() {  // drag an element's marker along the loop: its corner goes there
  const el = $("nichols");
  let drag = null;
  el.addEventListener("mousedown", (ev) => {
    if (ev.shiftKey) return;
    let best = null, bestD = 10;
    for (const m of elementMarkers(effectiveG())) {
      const p = nicholsPixel(m.x, m.y), d = Math.hypot(p.x - ev.clientX, p.y - ev.clientY);
      if (d < bestD) { best = m; bestD = d; }
    }
    if (!best) return;
    ev.preventDefault(); ev.stopPropagation();
    pushUndo();
    drag = best.i;
  }, true);
  window.addEventListener("mousemove", (ev) => {
    if (drag === null) return;
    const G = effectiveG(), ws = S.problem.nominal.dense.omega_rad_s;
    let bestW = null, bestD = Infinity;
    for (const w of ws) {
      const [x, y] = loopAt(G, w), p = nicholsPixel(x, y), d = Math.hypot(p.x - ev.clientX, p.y - ev.clientY);
      if (d < bestD) { bestD = d; bestW = w; }
    }
    const e = S.G[drag], wr = Math.round(bestW * 1e4) / 1e4;
    if (e.kind === "real_zero" || e.kind === "real_pole") e.w = e.w < 0 ? -wr : wr;
    else if (e.kind === "complex_zero" || e.kind === "complex_pole") e.wn = wr;
    else e.w = wr;
    syncInputs(); draw();
  });
  window.addEventListener("mouseup", () => { drag = null; });
}
function boundTraces() {
  const P = S.problem, spec = S.boundSpec;
  return P.regions[spec].map(([xs, ys], i) => ({ x: xs.map((v) => (v === null ? null : v)), y: ys, mode: "lines",
    fill: "toself", fillcolor: COLORS[i % COLORS.length] + "33", line: { color: COLORS[i % COLORS.length], width: 1 },
    name: `B(${P.omegas_rad_s[i]})`, hoverinfo: "name", connectgaps: false }));
}
function templateTraces() {
  if (!$("show-templates").checked) return [];
  const P = S.problem;
  return P.templates.map((t, i) => ({ x: t.phase_deg, y: t.mag_db, mode: "markers", hoverinfo: "skip", showlegend: false,
    marker: { size: 2, color: COLORS[i % COLORS.length] }, name: `template ${t.omega_rad_s}` }));
}
let chartReady = false;
// the grid, the bounds and the templates, built once per problem and choice: the same arrays each
// draw, so that Plotly.react recomputes only the loop's traces while dragging
let staticCache = { key: null, traces: null };
function staticTraces() {
  const key = [S.problem.family, S.problem.spec, S.boundSpec, $("show-templates").checked].join("|");
  if (staticCache.key !== key) staticCache = { key, traces: [...nicholsGrid(), ...boundTraces(), ...templateTraces()] };
  return staticCache.traces;
}
// The Nichols chart is two Plotly figures stacked with the same axes: below, what does not move
// (the grid, the bounds, the templates: redrawn only when they change), above, transparent, the
// loop and its markers, the only traces a drag redraws. Zooming the top one zooms both.
function nicholsLayout(top) {
  const ranges = S.nicholsRanges || { x: [-360, 0], y: [-60, 60] };
  return { margin: { l: 50, r: 120, t: 10, b: 40, autoexpand: false },
    xaxis: { title: { text: "phase (deg)" }, range: ranges.x, dtick: 45, fixedrange: !top, showgrid: !top, zeroline: !top },
    yaxis: { title: { text: "magnitude (dB)" }, range: ranges.y, fixedrange: !top, showgrid: !top, zeroline: !top },
    legend: { font: { size: 10 }, x: 1.02, xanchor: "left", y: 1 }, showlegend: !top, dragmode: top ? "zoom" : false,
    paper_bgcolor: top ? "rgba(0,0,0,0)" : "#fff", plot_bgcolor: top ? "rgba(0,0,0,0)" : "#fff" };
}
let drawnStatic = null, sidePending = false;
function draw() {
  const t0 = performance.now();
  const stat = staticTraces();
  if (drawnStatic !== stat) {  // legend entries of the loop's traces live with the bounds' legend
    Plotly.react("nichols-bg", [...stat, { x: [null], y: [null], mode: "lines", name: "L0 = G P0", line: { color: "#000", width: 2 } },
      { x: [null], y: [null], mode: "markers", name: "design ω", marker: { size: 10, color: "#777", line: { color: "#000", width: 1 } } }],
    nicholsLayout(false), { responsive: false, displayModeBar: false, staticPlot: true });
    drawnStatic = stat;
  }
  Plotly.react("nichols-fg", loopTraces(), nicholsLayout(true), { responsive: false });
  if (!chartReady) { chartReady = true; installDrag(); installElementDrag(); installPzDrag(); installZoomSync(); }
  renderReadouts();
  S.lastDrawMs = performance.now() - t0;
  if (!sidePending) {  // the pole-zero and Bode views follow at the next frame (one redraw per frame)
    sidePending = true;
    requestAnimationFrame(() => { sidePending = false; drawPz(); drawBode(); S.sideDoneAt = performance.now(); });
  }
  scheduleBands();
}
function installZoomSync() {
  const fg = $("nichols-fg");
  fg.on("plotly_relayout", (ev) => {
    if (ev["xaxis.autorange"] || ev["yaxis.autorange"]) {  // a double click: back to the whole chart
      S.nicholsRanges = null;
      const d = nicholsLayout(true);
      Plotly.relayout("nichols-fg", { "xaxis.range": d.xaxis.range, "yaxis.range": d.yaxis.range });
    } else {
      const fl = fg._fullLayout;
      S.nicholsRanges = { x: fl.xaxis.range.slice(), y: fl.yaxis.range.slice() };
    }
    const r = S.nicholsRanges || { x: [-360, 0], y: [-60, 60] };
    Plotly.relayout("nichols-bg", { "xaxis.range": r.x, "yaxis.range": r.y });
  });
}

// --- the pole-zero view: corner frequency (log) against damping; markers drag ---
function pzPoints() {  // one marker per element with a frequency: [list, index, w, zeta, kind]
  const out = [];
  for (const [name, list] of [["G", S.G], ["F", S.F]]) {
    list.forEach((e, i) => {
      if (e.kind === "real_zero" || e.kind === "real_pole") out.push([name, i, Math.abs(e.w), 1, e.kind]);
      else if (e.kind === "complex_zero" || e.kind === "complex_pole") out.push([name, i, e.wn, e.zeta, e.kind]);
      else if (e.kind === "lead" || e.kind === "lag") out.push([name, i, e.w, 1, e.kind]);
    });
  }
  return out;
}
const PZ_SYMBOL = { real_zero: "circle-open", complex_zero: "circle-open", real_pole: "x", complex_pole: "x",
  lead: "diamond", lag: "diamond-open" };
function drawPz() {
  const P = S.problem, pts = pzPoints(), traces = [];
  for (const name of ["G", "F"]) {
    const mine = pts.filter((p) => p[0] === name);
    traces.push({ x: mine.map((p) => p[2]), y: mine.map((p) => p[3]), mode: "markers", name: name,
      customdata: mine.map((p) => `${p[0]}:${p[1]}`), text: mine.map((p) => `${p[0]} ${p[4]} ${p[2].toPrecision(4)} rad/s`),
      hoverinfo: "text", marker: { size: 12, symbol: mine.map((p) => PZ_SYMBOL[p[4]]), color: name === "G" ? "#000" : "#2ca02c",
        line: { width: 2, color: name === "G" ? "#000" : "#2ca02c" } } });
  }
  // lead and lag blocks: their zero and pole, joined
  for (const p of pts.filter((q) => q[4] === "lead" || q[4] === "lag")) {
    const [wz, wp] = leadCorners((p[0] === "G" ? S.G : S.F)[p[1]]);
    traces.push({ x: [wz, wp], y: [1, 1], mode: "lines+markers", showlegend: false, hoverinfo: "skip",
      line: { color: "#999", width: 1 }, marker: { size: 6, symbol: p[4] === "lead" ? ["circle-open", "x"] : ["x", "circle-open"], color: "#999" } });
  }
  const shapes = P.omegas_rad_s.map((w, i) => ({ type: "line", x0: w, x1: w, y0: 0, y1: 1.6, line: { color: COLORS[i % COLORS.length], width: 1, dash: "dot" } }));
  const layout = { margin: { l: 40, r: 10, t: 6, b: 34 }, xaxis: { type: "log", range: [-2, 4], title: { text: "ω (rad/s)" }, fixedrange: true },
    yaxis: { range: [0, 1.6], title: { text: "ζ" }, fixedrange: true }, dragmode: false, showlegend: true, legend: { x: 1, xanchor: "right", y: 1 },
    shapes, uirevision: "keep" };
  Plotly.react("pz", traces, layout, { displayModeBar: false });
}
function pzPixel(name, i) {  // page coordinates of a marker (for tests and the drag)
  const el = $("pz"), fl = el._fullLayout, r = el.getBoundingClientRect();
  const p = pzPoints().find((q) => q[0] === name && q[1] === i);
  return { x: r.left + fl.xaxis._offset + fl.xaxis.l2p(Math.log10(p[2])), y: r.top + fl.yaxis._offset + fl.yaxis.l2p(p[3]) };
}
function installPzDrag() {
  const el = $("pz");
  let drag = null;
  el.addEventListener("mousedown", (ev) => {
    let best = null, bestD = 14;
    for (const p of pzPoints()) {
      const px = pzPixel(p[0], p[1]), d = Math.hypot(px.x - ev.clientX, px.y - ev.clientY);
      if (d < bestD) { best = p; bestD = d; }
    }
    if (!best) return;
    ev.preventDefault(); ev.stopPropagation();
    pushUndo();
    drag = { list: best[0], i: best[1] };
  }, true);
  window.addEventListener("mousemove", (ev) => {
    if (!drag) return;
    const fl = el._fullLayout, r = el.getBoundingClientRect();
    const w = Math.pow(10, fl.xaxis.p2l(ev.clientX - r.left - fl.xaxis._offset));
    const z = fl.yaxis.p2l(ev.clientY - r.top - fl.yaxis._offset);
    const e = (drag.list === "G" ? S.G : S.F)[drag.i];
    const wr = Math.round(w * 1e4) / 1e4;
    if (e.kind === "real_zero" || e.kind === "real_pole") e.w = e.w < 0 ? -wr : wr;
    else if (e.kind === "lead" || e.kind === "lag") e.w = wr;
    else { e.wn = wr; e.zeta = Math.min(Math.max(Math.round(z * 1000) / 1000, 0.01), 1.6); }
    syncInputs(); draw();
  });
  window.addEventListener("mouseup", () => { drag = null; });
}
function syncInputs() {  // the number fields follow a drag
  for (const [tableId, list] of [["elements", S.G], ["f-elements", S.F]]) {
    list.forEach((e, i) => { for (const f of FIELDS[e.kind]) { const inp = $(`${tableId}-${i}-${f}`); if (inp) inp.value = e[f]; } });
  }
}

// --- Bode of L0, G and F, computed here on the dense grid of P0 ---
function drawBode() {
  const P = S.problem, d = P.nominal.dense, G = effectiveG(), w = d.omega_rad_s;
  const mag = (els) => w.map((x) => { const r = responseOf(els, x); return 20 * Math.log10(Math.hypot(r[0], r[1])); });
  const pha = (els) => w.map((x) => els.reduce((a, e) => a + elementPhase(e, x), 0));
  const gm = mag(G), gp = pha(G);
  const traces = [
    { x: w, y: gm.map((v, i) => v + d.mag_db[i]), name: "|L0|", line: { color: "#000" } },
    { x: w, y: gm, name: "|G|", line: { color: "#1f77b4" } },
    { x: w, y: gp.map((v, i) => v + d.phase_deg[i]), name: "∠L0", yaxis: "y2", line: { color: "#000", dash: "dot" } },
    { x: w, y: gp, name: "∠G", yaxis: "y2", line: { color: "#1f77b4", dash: "dot" } }];
  if (S.F.length) {
    traces.push({ x: w, y: mag(S.F), name: "|F|", line: { color: "#2ca02c" } },
      { x: w, y: pha(S.F), name: "∠F", yaxis: "y2", line: { color: "#2ca02c", dash: "dot" } });
  }
  Plotly.react("bode", traces, { margin: { l: 45, r: 10, t: 6, b: 34 }, xaxis: { type: "log", title: { text: "ω (rad/s)" } },
    yaxis: { title: { text: "dB" }, domain: [0.45, 1] }, yaxis2: { title: { text: "deg" }, domain: [0, 0.4] }, legend: { font: { size: 10 } },
    uirevision: "keep" }, { displayModeBar: false });
}

// --- bands over the family from the server's dense check (|T|, |F T|, step responses) ---
let bandsTimer = null, bandsBusy = false, bandsAgain = false;
function scheduleBands() {
  if (!$("auto-bands").checked) return;
  clearTimeout(bandsTimer);
  bandsTimer = setTimeout(() => fetchBands().catch((e) => status(e.message)), 400);
}
async function fetchBands() {
  if (bandsBusy) { bandsAgain = true; return; }
  bandsBusy = true;
  try {
    const t0 = performance.now();
    const req = request();
    const [res, cost] = await Promise.all([api("/api/responses", req),
      api("/api/cost", { family: req.family, spec: req.spec, G: req.G })]);
    S.bands = res;
    renderCheck(res.check, cost);
    drawBands(res.curves);
    status(`dense check ${(performance.now() - t0).toFixed(0)} ms`);
    document.body.dataset.bands = String(Number(document.body.dataset.bands || 0) + 1);
  } finally {
    bandsBusy = false;
    if (bandsAgain) { bandsAgain = false; fetchBands().catch((e) => status(e.message)); }
  }
}
function band(x, lo, hi, name, color) {
  return [{ x, y: hi, mode: "lines", line: { width: 0 }, showlegend: false, hoverinfo: "skip" },
    { x, y: lo, mode: "lines", fill: "tonexty", fillcolor: color + "55", line: { width: 0 }, name }];
}
function drawBands(c) {
  const w = c.omega_rad_s, pf = [...band(w, c.t_db_min, c.t_db_max, "|T| over the family", "#1f77b4")];
  if (c.ft_db_min) pf.push(...band(w, c.ft_db_min, c.ft_db_max, "|F T| over the family", "#2ca02c"));
  if (c.tu_db) pf.push({ x: w, y: c.tu_db, name: "|Tu|", line: { color: "#d62728" } }, { x: w, y: c.tl_db, name: "|Tl|", line: { color: "#ff7f0e" } });
  Plotly.react("prefilter", pf, { margin: { l: 45, r: 10, t: 6, b: 34 }, xaxis: { type: "log", title: { text: "ω (rad/s)" } },
    yaxis: { title: { text: "dB" }, range: [-60, 10] }, legend: { font: { size: 10 } }, uirevision: "keep" }, { displayModeBar: false });
  const st = [];
  if (c.step_t_s) {
    st.push(...band(c.step_t_s, c.step_y_min, c.step_y_max, "F T over the family", "#2ca02c"),
      { x: c.step_t_s, y: c.step_tu, name: "Tu", line: { color: "#d62728" } }, { x: c.step_t_s, y: c.step_tl, name: "Tl", line: { color: "#ff7f0e" } });
  }
  Plotly.react("step", st, { margin: { l: 45, r: 10, t: 6, b: 34 }, xaxis: { title: { text: "t (s)" } }, yaxis: { title: { text: "fraction of the step" } },
    legend: { font: { size: 10 } }, uirevision: "keep",
    annotations: c.step_t_s ? [] : [{ text: "no F (or no tracking spec): no step responses", showarrow: false, xref: "paper", yref: "paper", x: 0.5, y: 0.5 }] },
  { displayModeBar: false });
}
function installDrag() {  // shift + drag on the chart moves the loop vertically (the gain)
  const el = $("nichols");
  let start = null;
  el.addEventListener("mousedown", (ev) => {
    if (!ev.shiftKey) return;
    ev.preventDefault(); ev.stopPropagation();
    start = { y: ev.clientY, off: S.offsetDb }; pushUndo();
  }, true);
  window.addEventListener("mousemove", (ev) => {
    if (!start) return;
    const ya = $("nichols-fg")._fullLayout.yaxis, dbPerPx = (ya.range[1] - ya.range[0]) / ya._length;
    setOffset(start.off + (start.y - ev.clientY) * dbPerPx);
  });
  window.addEventListener("mouseup", () => { start = null; });
}
function setOffset(db) {
  S.offsetDb = Math.round(db * 100) / 100;
  $("gain-slider").value = S.offsetDb; $("gain-offset").textContent = S.offsetDb.toFixed(2) + " dB";
  draw();
}

// --- the element lists ---
function pushUndo() { S.undo.push(JSON.stringify([S.G, S.F, S.offsetDb])); S.redo = []; }
function restore(snap) { [S.G, S.F, S.offsetDb] = JSON.parse(snap); renderElements(); setOffset(S.offsetDb); }
function renderList(tableId, list) {
  const t = $(tableId);
  t.innerHTML = "<tr><th>element</th><th>values</th><th></th></tr>";
  list.forEach((e, i) => {
    const tr = document.createElement("tr");
    tr.innerHTML = `<td>${e.kind}</td>`;
    const td = document.createElement("td");
    for (const f of FIELDS[e.kind]) {
      const inp = document.createElement("input");
      inp.type = "number"; inp.step = "any"; inp.value = e[f]; inp.id = `${tableId}-${i}-${f}`; inp.title = f;
      inp.addEventListener("change", () => { pushUndo(); e[f] = f === "n" ? parseInt(inp.value, 10) : parseFloat(inp.value); draw(); });
      td.append(f + " ", inp, " ");
    }
    tr.append(td);
    const del = document.createElement("td");
    const b = document.createElement("button"); b.textContent = "×";
    b.addEventListener("click", () => { pushUndo(); list.splice(i, 1); renderElements(); draw(); });
    del.append(b); tr.append(del); t.append(tr);
  });
}
function renderElements() { renderList("elements", S.G); renderList("f-elements", S.F); }
function renderReadouts() {
  const P = S.problem, r = readouts(), t = $("readouts");
  let html = "<tr><th>ω rad/s</th>" + P.specs.map((s) => `<th>${s}</th>`).join("") + "</tr>";
  P.omegas_rad_s.forEach((w, i) => {
    html += `<tr><th style="color:${COLORS[i % COLORS.length]}">${w}</th>`;
    for (const s of P.specs) {
      const v = r[s][i];
      const cls = v === null ? "free" : v >= 0 ? "ok" : "bad";
      html += `<td class="${cls}" id="ro-${s}-${i}" data-margin="${v === null ? "" : v}">${v === null ? "free" : v.toFixed(2)}</td>`;
    }
    html += "</tr>";
  });
  t.innerHTML = html;
}

// --- the server's dense check and save ---
function request() { return { family: S.problem.family, spec: S.problem.spec, G: { elements: effectiveG() },
  F: S.F.length ? { elements: S.F } : null }; }
async function denseCheck() {
  status("checking...");
  await fetchBands();
}
function renderCheck(rep, cost) {
  let html = `<p id="check-passed">${rep.passed ? "passed" : "FAILED"} over ${rep.n_plants} plants x ${rep.n_omega} frequencies</p>`;
  html += "<table><tr><th>spec</th><th>worst</th><th>limit</th><th>margin</th><th>unit</th></tr>";
  for (const row of rep.rows) {
    const f = (v) => (v === null ? "-" : Number(v).toPrecision(4));
    html += `<tr><td>${row.spec}</td><td>${f(row.value)}</td><td>${f(row.limit)}</td><td class="${row.passed ? "ok" : "bad"}">${f(row.margin)}</td><td>${row.unit}</td></tr>`;
  }
  html += `</table><p id="cost">noise-to-duty cost: ${cost.noise_rms_gain_duty_per_n?.toPrecision(4)} duty/N rms, hf gain ${cost.hf_gain_duty_per_n?.toPrecision(4)} duty/N</p>`;
  $("check-out").innerHTML = html;
}
// --- "shape automatically from here": the loop-shaping search as a background job ---
async function autoShape() {
  const req = request();
  const job = await api("/api/shape", { family: req.family, spec: req.spec, G: req.G, budget: $("auto-budget").value });
  S.job = job.id; $("auto-cancel").disabled = false; $("auto").disabled = true; $("auto-out").innerHTML = "";
  document.body.dataset.job = "running";
  for (;;) {
    const j = await api(`/api/jobs/${job.id}`);
    $("auto-progress").value = j.fraction; $("auto-step").textContent = `${j.step} (${j.elapsed_s.toFixed(1)} s)`;
    if (j.state !== "running") { autoDone(j); return; }
    await new Promise((r) => setTimeout(r, 300));
  }
}
function autoDone(j) {
  $("auto-cancel").disabled = true; $("auto").disabled = false; S.job = null;
  document.body.dataset.job = j.state;
  if (j.state === "done") {
    const r = j.result;
    $("auto-out").innerHTML = `<p id="auto-result">found G: cost ${r.noise_rms_gain_duty_per_n.toPrecision(4)} duty/N rms, the search's check
      ${r.passed ? "passed" : "failed" + (r.failed_specs.length ? ": " + r.failed_specs.join(", ") : "")}, ${r.n_evals} evaluations
      <button id="auto-apply">use it</button></p>`;
    $("auto-apply").addEventListener("click", () => { pushUndo(); S.G = r.G; renderElements(); setOffset(0); });
  } else $("auto-out").innerHTML = `<p id="auto-result">${j.state}${j.error ? ": " + escapeHtml(j.error) : ""}</p>`;
}
async function save() {
  status("saving (the dense check runs on the server)...");
  const r = await api("/api/designs", request());
  $("save-out").innerHTML = `<p id="saved" data-id="${r.id}">saved <b>${r.id}</b>: ${r.passed ? "check passed" : "check failed: " + r.failed_specs.join(", ")}</p>`;
  status("saved " + r.id);
}

const isFile = (ref) => /\.(toml|csv)$/i.test(ref);
// The problem and the starting G/F: a design version (with the family and spec files it was designed
// for, if any), or a family, spec and controller as `workbench design check` takes them (the first
// load: the server's, `workbench studio --family --spec --controller`).
async function loadProblem() {
  const q = new URLSearchParams();
  const version = $("version").value.trim();
  const ref = { family: $("family").value.trim(), spec: $("spec").value.trim(), controller: $("controller").value.trim() };
  if (version) {
    q.set("version", version);
    for (const k of ["family", "spec"]) if (isFile(ref[k])) q.set(k, ref[k]);
  } else if (S.problem) for (const [k, v] of Object.entries(ref)) if (v) q.set(k, v);
  status("computing the bounds...");
  const P = await api("/api/problem?" + q.toString());
  S.problem = P; S.G = P.G; S.F = P.F || []; S.offsetDb = 0; S.undo = []; S.redo = [];
  $("family").value = P.family; $("spec").value = P.spec; $("controller").value = P.controller || "";
  $("bound-spec").innerHTML = P.specs.map((s) => `<option ${s === S.boundSpec ? "selected" : ""}>${s}</option>`).join("");
  $("add-kind").innerHTML = P.element_kinds.map((k) => `<option>${k}</option>`).join("");
  renderElements(); setOffset(0);
  status("ready");
  document.body.dataset.ready = "shape";
}

// --- the store view ---
async function listCatalog() {
  const q = new URLSearchParams();
  for (const [k, id] of [["stage", "f-stage"], ["tag", "f-tag"], ["status", "f-status"]]) if ($(id).value) q.set(k, $(id).value);
  const rows = await api("/api/versions?" + q.toString());
  let html = "<tr><th>id</th><th>stage</th><th>status</th><th>created</th><th>tags</th><th>label</th></tr>";
  for (const r of rows) html += `<tr data-id="${r.id}"><td>${r.id}</td><td>${r.stage}</td><td>${r.status}</td><td>${r.created.slice(0, 19)}</td><td>${(r.tags || []).join(", ")}${r.latest ? " latest" : ""}</td><td>${r.reason || ""}</td></tr>`;
  $("catalog").innerHTML = html;
  $("catalog").querySelectorAll("tr[data-id]").forEach((tr) => tr.addEventListener("click", () => showVersion(tr.dataset.id)));
  document.body.dataset.ready = "store";
}
async function showVersion(id) {
  const v = await api(`/api/versions/${encodeURIComponent(id)}`);
  const reports = await api(`/api/versions/${encodeURIComponent(id)}/reports`);
  const d = $("detail");
  d.innerHTML = `<h3>${v.id} (${v.stage}, ${v.status})</h3>`;
  if (v.stage === "design") d.innerHTML += `<p><a href="#shape" id="open-shape">open in the shaping view</a></p>`;
  d.innerHTML += '<h4>lineage</h4><div id="lineage"></div><h4>recordings</h4><div id="recordings"></div>';
  if (reports.length) d.innerHTML += `<h4>report</h4><p><a id="report-link" target="_blank" href="/api/versions/${reports[reports.length - 1]}/files/report.html">open the report</a></p><iframe id="report" src="/api/versions/${reports[reports.length - 1]}/files/report.html"></iframe>`;
  d.innerHTML += "<h4>artefacts</h4><ul>" + v.artefacts.map((a) => `<li><a target="_blank" href="/api/versions/${v.id}/files/${encodeURIComponent(a.name)}">${a.name}</a> (${a.size} B)</li>`).join("") + "</ul>";
  d.innerHTML += "<h4>tables</h4>" + v.tables.map((t) => `<button class="tbl" data-t="${t}">${t}</button>`).join(" ") + '<div id="table-out"></div>';
  d.innerHTML += `<h4>manifest</h4><pre>${escapeHtml(JSON.stringify(v.manifest, null, 1))}</pre>`;
  if (v.stage === "design" || v.stage === "validate") {
    $("cmp-b").value = $("cmp-a").value && $("cmp-a").value !== v.id ? v.id : $("cmp-b").value;
    if (!$("cmp-a").value) $("cmp-a").value = v.id;
  }
  d.querySelectorAll("button.tbl").forEach((b) => b.addEventListener("click", () => showTable(v.id, b.dataset.t, 0)));
  showLineage(v.id).catch((e) => status(e.message));
  showRecordings(v.id).catch((e) => status(e.message));
  const open = $("open-shape");
  if (open) open.addEventListener("click", () => { $("version").value = v.id; route("shape"); loadProblem(); });
}
async function showTable(id, name, offset) {
  const t = await api(`/api/versions/${id}/tables/${encodeURIComponent(name)}?offset=${offset}&limit=50`);
  let html = `<p>${name}: rows ${t.offset + 1}-${Math.min(t.offset + t.limit, t.total)} of ${t.total}
    <button id="tprev">prev</button><button id="tnext">next</button></p><table><tr>`;
  html += t.columns.map((c) => `<th>${c}${t.units[c] ? " (" + t.units[c] + ")" : ""}</th>`).join("") + "</tr>";
  for (const r of t.rows) html += "<tr>" + r.map((x) => `<td>${x === null ? "-" : typeof x === "number" ? Number(x).toPrecision(6) : escapeHtml(String(x))}</td>`).join("") + "</tr>";
  $("table-out").innerHTML = html + "</table>";
  $("tprev").addEventListener("click", () => showTable(id, name, Math.max(0, offset - 50)));
  $("tnext").addEventListener("click", () => { if (offset + 50 < t.total) showTable(id, name, offset + 50); });
}
// --- the lineage graph: one column per distance from the version (ancestors left), SVG ---
async function showLineage(id) {
  const g = await api(`/api/versions/${encodeURIComponent(id)}/lineage`);
  const cols = {};
  for (const n of g.nodes) (cols[n.depth] = cols[n.depth] || []).push(n);
  const depths = Object.keys(cols).map(Number).sort((a, b) => b - a);
  const W = 190, H = 34, pos = {};
  depths.forEach((dp, ci) => cols[dp].forEach((n, ri) => { pos[n.id] = [10 + ci * W, 10 + ri * (H + 10)]; }));
  const height = 20 + Math.max(...depths.map((dp) => cols[dp].length)) * (H + 10);
  let svg = `<svg class="lineage" width="${20 + depths.length * W}" height="${height}"><defs><marker id="arr" viewBox="0 0 10 10" refX="10" refY="5" markerWidth="6" markerHeight="6" orient="auto"><path d="M0,0L10,5L0,10z" fill="#567"/></marker></defs>`;
  for (const [a, b] of g.edges) {
    if (!pos[a] || !pos[b]) continue;
    svg += `<line x1="${pos[a][0] + W - 30}" y1="${pos[a][1] + H / 2}" x2="${pos[b][0]}" y2="${pos[b][1] + H / 2}" stroke="#567" marker-end="url(#arr)"/>`;
  }
  for (const n of g.nodes) {
    const [x, y] = pos[n.id];
    svg += `<a class="node" data-id="${n.id}"><rect class="${n.id === g.id ? "here" : ""}" x="${x}" y="${y}" width="${W - 30}" height="${H}"/>
      <text x="${x + 5}" y="${y + 14}">${n.stage} (${n.status})</text><text x="${x + 5}" y="${y + 28}">${n.id.slice(0, 24)}</text>
      <title>${escapeHtml(n.id + (n.label ? ": " + n.label : ""))}</title></a>`;
  }
  $("lineage").innerHTML = svg + "</svg>";
  $("lineage").querySelectorAll("a.node").forEach((a) => a.addEventListener("click", () => showVersion(a.dataset.id)));
}

// --- MCAP channels against time, decimated by the server; zooming asks for the range again ---
async function showRecordings(id) {
  const r = await api(`/api/versions/${encodeURIComponent(id)}/recordings`);
  if (!r.recordings.length) { $("recordings").textContent = "none"; return; }
  let html = '<div class="row"><select id="rec-channel">';
  const chans = [];
  for (const rec of r.recordings) for (const c of rec.channels) chans.push([rec.name, c.topic, c.n_messages]);
  chans.forEach(([name, topic, n], i) => { html += `<option value="${i}">${escapeHtml(name)}: ${escapeHtml(topic)} (${n})</option>`; });
  html += '</select><button id="rec-plot">plot</button> <span id="rec-info"></span></div><div id="channel" class="chart" style="height:360px"></div>';
  $("recordings").innerHTML = html;
  S.channels = chans;
  $("rec-plot").addEventListener("click", () => plotChannel(id, null).catch((e) => status(e.message)));
}
async function plotChannel(id, range) {
  const [name, topic] = S.channels[Number($("rec-channel").value)];
  const q = new URLSearchParams({ recording: name, topic, max_points: "2000" });
  if (range) { q.set("t0_s", range[0]); q.set("t1_s", range[1]); }
  const c = await api(`/api/versions/${encodeURIComponent(id)}/channel?` + q.toString());
  const traces = Object.entries(c.fields).map(([f, v]) => ({ x: v.t_s, y: v.y, mode: "lines", name: f + (c.units[f] ? ` (${c.units[f]})` : "") }));
  const el = $("channel");
  Plotly.react(el, traces, { margin: { l: 50, r: 10, t: 6, b: 34 }, xaxis: { title: { text: "t (s)" }, range: range || undefined },
    yaxis: { autorange: true }, legend: { font: { size: 10 } } });
  $("rec-info").textContent = `${c.n_in_range} of ${c.n_total} samples in view${c.decimated ? ", decimated (min/max per bucket)" : ""}`;
  el.dataset.points = String(traces.reduce((a, t) => a + t.x.length, 0));
  el.dataset.decimated = String(c.decimated);
  if (!el.dataset.zoom) {
    el.dataset.zoom = "1";
    el.on("plotly_relayout", (ev) => {
      if (ev["xaxis.range[0]"] !== undefined) plotChannel(id, [ev["xaxis.range[0]"], ev["xaxis.range[1]"]]).catch((e) => status(e.message));
      else if (ev["xaxis.autorange"]) plotChannel(id, null).catch((e) => status(e.message));
    });
  }
}

// --- two designs or two validations side by side ---
async function compare() {
  const a = $("cmp-a").value.trim(), b = $("cmp-b").value.trim();
  const r = await api(`/api/compare?a=${encodeURIComponent(a)}&b=${encodeURIComponent(b)}`);
  const out = $("compare-out");
  const f = (v) => (v === null || v === undefined ? "-" : typeof v === "number" ? Number(v).toPrecision(4) : escapeHtml(String(v)));
  const side = (x) => {
    let h = `<div><h4>${x.id}</h4><p>${escapeHtml(x.label || "")}</p>`;
    if (r.stage === "design") {
      h += `<p>structure ${x.structure}, ${x.passed ? "check passed" : "check failed"}, cost ${f(x.cost && x.cost[0])} duty/N rms</p>`;
      h += "<table><tr><th>spec</th><th>worst</th><th>limit</th><th>margin</th><th>unit</th></tr>";
      for (const row of (x.check ? x.check.rows : [])) h += `<tr><td>${row.spec}</td><td>${f(row.value)}</td><td>${f(row.limit)}</td><td class="${row.passed ? "ok" : "bad"}">${f(row.margin)}</td><td>${row.unit}</td></tr>`;
      h += "</table>";
    } else {
      const rows = x.summary || [];
      const cols = rows.length ? Object.keys(rows[0]) : [];
      h += "<table><tr>" + cols.map((c) => `<th>${c}</th>`).join("") + "</tr>";
      for (const row of rows) h += "<tr>" + cols.map((c) => `<td>${f(row[c])}</td>`).join("") + "</tr>";
      h += "</table>";
    }
    return h + "</div>";
  };
  out.innerHTML = `<div class="side-by-side" id="compare-table">${side(r.a)}${side(r.b)}</div>` + (r.stage === "design" ? '<div id="compare-nichols" class="chart" style="height:420px"></div>' : "");
  if (r.stage === "design") {
    const traces = [...nicholsGrid()];
    // each design's combined bound, a colour per design frequency as in the shaping view: filled and
    // once when both designs have the same bounds, else a's solid and b's dashed (outlines only)
    const same = r.a.bounds && r.b.bounds && JSON.stringify(r.a.bounds) === JSON.stringify(r.b.bounds);
    for (const [x, dash] of [[r.a, "solid"], [r.b, "dash"]]) {
      if (!x.bounds || (same && x === r.b)) continue;
      const who = same ? "both" : x.id.slice(0, 20);
      x.bounds.regions.forEach(([xs, ys], i) => {
        const c = COLORS[i % COLORS.length];
        traces.push({ x: xs, y: ys, mode: "lines", fill: same ? "toself" : "none", fillcolor: c + "22",
          line: { color: c, width: 1, dash }, connectgaps: false, hoverinfo: "name",
          name: `bounds of ${who} ω = ${x.bounds.omegas_rad_s[i]}` });
      });
    }
    for (const [x, color] of [[r.a, "#1f77b4"], [r.b, "#d62728"]]) if (x.L0) traces.push({ x: x.L0.phase_deg, y: x.L0.mag_db, mode: "lines", name: "L0 of " + x.id.slice(0, 20), line: { color, width: 2 } });
    Plotly.react("compare-nichols", traces, { margin: { l: 50, r: 10, t: 6, b: 40 }, xaxis: { title: { text: "phase (deg)" }, range: [-360, 0], dtick: 45 },
      yaxis: { title: { text: "magnitude (dB)" }, range: [-60, 60] } });
  }
  document.body.dataset.compared = r.stage;
}
function escapeHtml(s) { return s.replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c])); }

function route(name) {
  for (const v of ["shape", "store"]) $("view-" + v).hidden = v !== name;
  if (location.hash !== "#" + name) history.replaceState(null, "", "#" + name);
}
function onHash() {
  const name = location.hash === "#store" ? "store" : "shape";
  route(name);
  if (name === "store") listCatalog().catch((e) => status(e.message));
  else if (!S.problem) loadProblem().catch((e) => status(e.message));
}

$("load").addEventListener("click", () => loadProblem().catch((e) => status(e.message)));
$("bound-spec").addEventListener("change", () => { S.boundSpec = $("bound-spec").value; draw(); });
$("show-templates").addEventListener("change", draw);
$("gain-slider").addEventListener("input", () => { setOffset(parseFloat($("gain-slider").value)); });
$("gain-slider").addEventListener("mousedown", pushUndo);
$("add").addEventListener("click", () => {
  pushUndo(); const k = $("add-kind").value;
  ($("add-to").value === "F" ? S.F : S.G).push({ kind: k, ...DEFAULTS[k] }); renderElements(); draw();
});
$("auto").addEventListener("click", () => autoShape().catch((e) => { status(e.message); autoDone({ state: "failed", error: e.message }); }));
$("auto-cancel").addEventListener("click", () => { if (S.job) api(`/api/jobs/${S.job}`, undefined, "DELETE").catch((e) => status(e.message)); });
$("compare").addEventListener("click", () => compare().catch((e) => status(e.message)));
$("undo").addEventListener("click", () => { if (S.undo.length) { S.redo.push(JSON.stringify([S.G, S.F, S.offsetDb])); restore(S.undo.pop()); } });
$("redo").addEventListener("click", () => { if (S.redo.length) { S.undo.push(JSON.stringify([S.G, S.F, S.offsetDb])); restore(S.redo.pop()); } });
$("check").addEventListener("click", () => denseCheck().catch((e) => status(e.message)));
$("save").addEventListener("click", () => save().catch((e) => status(e.message)));
$("refresh").addEventListener("click", () => listCatalog().catch((e) => status(e.message)));
window.addEventListener("hashchange", onHash);
window.studio = { state: S, readouts, effectiveG, setOffset, draw, pzPixel, elementPixel, fetchBands };
onHash();
