// The QFT studio's page: the shaping view (Nichols chart, G by elements, readouts computed here)
// and the store view. The numbers that are saved or reported are computed by the server.
"use strict";

const $ = (id) => document.getElementById(id);
const S = { problem: null, G: [], F: [], offsetDb: 0, undo: [], redo: [], boundSpec: "combined" };
const COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
  "#bcbd22", "#17becf", "#393b79", "#637939"];
const FIELDS = { gain: ["k"], integrator: ["n"], real_zero: ["w"], real_pole: ["w"],
  complex_zero: ["wn", "zeta"], complex_pole: ["wn", "zeta"] };
const DEFAULTS = { gain: { k: 1 }, integrator: { n: 1 }, real_zero: { w: 10 }, real_pole: { w: 100 },
  complex_zero: { wn: 10, zeta: 0.7 }, complex_pole: { wn: 100, zeta: 0.7 } };

async function api(path, body) {
  const opt = body === undefined ? {} : { method: "POST", headers: { "Content-Type": "application/json" },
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
  }
  throw new Error("unknown element " + e.kind);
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
  return [{ x, y, mode: "lines", name: "L0 = G P0", line: { color: "#000", width: 2 } },
    { x: mx, y: my, mode: "markers", name: "design ω", text: P.omegas_rad_s.map((w) => `ω = ${w} rad/s`),
      marker: { size: 10, color: P.omegas_rad_s.map((_, i) => COLORS[i % COLORS.length]), line: { color: "#000", width: 1 } } }];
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
function draw() {
  const layout = { margin: { l: 50, r: 10, t: 10, b: 40 }, xaxis: { title: "phase (deg)", range: [-360, 0], dtick: 45 },
    yaxis: { title: "magnitude (dB)", range: [-60, 60] }, legend: { font: { size: 10 } }, dragmode: "zoom", uirevision: "keep" };
  const data = [...nicholsGrid(), ...boundTraces(), ...templateTraces(), ...loopTraces()];
  Plotly.react("nichols", data, layout, { responsive: false });
  if (!chartReady) { chartReady = true; installDrag(); }
  renderReadouts();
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
    const ya = el._fullLayout.yaxis, dbPerPx = (ya.range[1] - ya.range[0]) / ya._length;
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
  const t0 = performance.now();
  const [rep, cost] = await Promise.all([api("/api/check", request()),
    api("/api/cost", { family: S.problem.family, spec: S.problem.spec, G: { elements: effectiveG() } })]);
  let html = `<p id="check-passed">${rep.passed ? "passed" : "FAILED"} over ${rep.n_plants} plants x ${rep.n_omega} frequencies</p>`;
  html += "<table><tr><th>spec</th><th>worst</th><th>limit</th><th>margin</th><th>unit</th></tr>";
  for (const row of rep.rows) {
    const f = (v) => (v === null ? "-" : Number(v).toPrecision(4));
    html += `<tr><td>${row.spec}</td><td>${f(row.value)}</td><td>${f(row.limit)}</td><td class="${row.passed ? "ok" : "bad"}">${f(row.margin)}</td><td>${row.unit}</td></tr>`;
  }
  html += `</table><p id="cost">noise-to-duty cost: ${cost.noise_rms_gain_duty_per_n?.toPrecision(4)} duty/N rms, hf gain ${cost.hf_gain_duty_per_n?.toPrecision(4)} duty/N</p>`;
  $("check-out").innerHTML = html;
  status(`check ${(performance.now() - t0).toFixed(0)} ms`);
}
async function save() {
  status("saving (the dense check runs on the server)...");
  const r = await api("/api/designs", request());
  $("check-out").innerHTML = `<p id="saved">saved <b>${r.id}</b>: ${r.passed ? "check passed" : "check failed: " + r.failed_specs.join(", ")}</p>`;
  status("saved " + r.id);
}

async function loadProblem() {
  const q = new URLSearchParams();
  const version = $("version").value.trim();
  if (version) q.set("version", version); else { q.set("family", $("family").value.trim()); q.set("spec", $("spec").value.trim()); }
  status("computing the bounds...");
  const P = await api("/api/problem?" + q.toString());
  S.problem = P; S.G = P.G; S.F = P.F || []; S.offsetDb = 0; S.undo = []; S.redo = [];
  $("family").value = P.family; $("spec").value = P.spec;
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
  d.innerHTML += "<h4>artefacts</h4><ul>" + v.artefacts.map((a) => `<li><a target="_blank" href="/api/versions/${v.id}/files/${encodeURIComponent(a.name)}">${a.name}</a> (${a.size} B)</li>`).join("") + "</ul>";
  d.innerHTML += "<h4>tables</h4>" + v.tables.map((t) => `<button class="tbl" data-t="${t}">${t}</button>`).join(" ") + '<div id="table-out"></div>';
  d.innerHTML += `<h4>manifest</h4><pre>${escapeHtml(JSON.stringify(v.manifest, null, 1))}</pre>`;
  if (reports.length) d.innerHTML += `<h4>report</h4><iframe id="report" src="/api/versions/${reports[reports.length - 1]}/files/report.html"></iframe>`;
  d.querySelectorAll("button.tbl").forEach((b) => b.addEventListener("click", () => showTable(v.id, b.dataset.t, 0)));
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
$("add").addEventListener("click", () => { pushUndo(); const k = $("add-kind").value; S.G.push({ kind: k, ...DEFAULTS[k] }); renderElements(); draw(); });
$("undo").addEventListener("click", () => { if (S.undo.length) { S.redo.push(JSON.stringify([S.G, S.F, S.offsetDb])); restore(S.undo.pop()); } });
$("redo").addEventListener("click", () => { if (S.redo.length) { S.undo.push(JSON.stringify([S.G, S.F, S.offsetDb])); restore(S.redo.pop()); } });
$("check").addEventListener("click", () => denseCheck().catch((e) => status(e.message)));
$("save").addEventListener("click", () => save().catch((e) => status(e.message)));
$("refresh").addEventListener("click", () => listCatalog().catch((e) => status(e.message)));
window.addEventListener("hashchange", onHash);
window.studio = { state: S, readouts, effectiveG, setOffset, draw };
onHash();
