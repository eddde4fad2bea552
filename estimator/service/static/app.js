// bolt-tension page: plain JavaScript, plain SVG, no external library (works offline).
"use strict";

const $ = (id) => document.getElementById(id);
const SVG_NS = "http://www.w3.org/2000/svg";
const RECORD_SECONDS = 2.0;
let chosen = [];          // File objects to estimate
let lastRows = [];        // [{result, id}] of the last estimate

function authHeaders() {
  const t = $("token").value.trim();
  if (t) localStorage.setItem("bolt-tension-token", t);
  return t ? { Authorization: "Bearer " + t } : {};
}

function showError(msg) {
  const e = $("error");
  e.textContent = msg;
  e.hidden = !msg;
}

function fmt(x, d = 2) {
  return (x === null || x === undefined || !isFinite(x)) ? "n/a" : Number(x).toFixed(d);
}

async function api(path, opts = {}) {
  const r = await fetch(path, { ...opts, headers: { ...(opts.headers || {}), ...authHeaders() } });
  let body = null;
  const type = r.headers.get("content-type") || "";
  if (type.includes("application/json")) body = await r.json();
  else body = await r.text();
  if (!r.ok) {
    const msg = body && body.error ? body.error : `HTTP ${r.status}`;
    const err = new Error(msg);
    err.status = r.status;
    throw err;
  }
  return { body, headers: r.headers };
}

// --- bolts ------------------------------------------------------------------------------
async function loadBolts() {
  try {
    const { body } = await api("/v1/bolts");
    const sel = $("bolt");
    sel.innerHTML = "";
    for (const b of body) {
      const o = document.createElement("option");
      o.value = b.name;
      o.textContent = b.name + (b.synthetic ? " (synthetic calibration)" : "");
      o.dataset.info = `${b.tension_range_kN[0]}–${b.tension_range_kN[1]} kN, ${b.n_modes} modes`;
      sel.appendChild(o);
    }
    const saved = localStorage.getItem("bolt-tension-bolt");
    if (saved && body.some((b) => b.name === saved)) sel.value = saved;
    boltInfo();
  } catch (e) {
    showError("cannot list the bolt types: " + e.message);
  }
}

function boltInfo() {
  const o = $("bolt").selectedOptions[0];
  $("bolt-info").textContent = o ? o.dataset.info : "";
  if (o) localStorage.setItem("bolt-tension-bolt", o.value);
}

// --- files ------------------------------------------------------------------------------
function choose(files) {
  chosen = Array.from(files);
  $("chosen").textContent = chosen.length ? chosen.map((f) => f.name).join(", ") : "no file chosen";
  if (chosen.length) estimate();
}

async function estimate() {
  if (!chosen.length) { showError("choose or drop a recording first (field 'files')"); return; }
  if (!$("bolt").value) { showError("choose a bolt type (field 'bolt')"); return; }
  const form = new FormData();
  for (const f of chosen) form.append("files", f, f.name);
  form.append("bolt", $("bolt").value);
  form.append("inversion", $("inversion").value);
  if (chosen.length > 1 && $("sequence").checked) form.append("sequence", "true");
  showError("");
  $("busy").hidden = false;
  $("estimate").disabled = true;
  try {
    const { body, headers } = await api("/v1/estimate", { method: "POST", body: form });
    const ids = (headers.get("x-result-ids") || "").split(",").filter(Boolean).map(Number);
    const results = Array.isArray(body) ? body : [body];
    lastRows = results.map((r, i) => ({ result: r, id: ids[i] }));
    const failed = results.filter((r) => r.status === "error");
    if (failed.length) showError(failed.map((r) => r.error).join("; "));
    renderAll();
  } catch (e) {
    $("result").hidden = true;
    showError(e.message);
  } finally {
    $("busy").hidden = true;
    $("estimate").disabled = false;
    loadHistory();
  }
}

// --- results ----------------------------------------------------------------------------
function renderAll() {
  const ok = lastRows.filter((r) => r.result.status !== "error");
  if (!ok.length) { $("result").hidden = true; return; }
  $("result").hidden = false;
  renderFilesTable();
  select(ok[ok.length - 1]);
  const tracked = lastRows.length > 1;
  $("track-fig").hidden = !tracked;
  if (tracked) drawTrack($("track"), lastRows.map((r) => r.result));
}

function renderFilesTable() {
  const box = $("files-table");
  if (lastRows.length < 2) { box.innerHTML = ""; return; }
  let html = "<table><thead><tr><th>step</th><th>file</th><th>tension (kN)</th>" +
    "<th>90 % interval</th><th>tracked (kN)</th><th>status</th></tr></thead><tbody>";
  lastRows.forEach((row, i) => {
    const r = row.result;
    const t = r.tension_kN || {};
    const tr = r.tracked_tension_kN;
    html += `<tr data-i="${i}"><td>${r.step ?? ""}</td><td>${esc(r.file)}</td>` +
      `<td>${fmt(t.median)}</td><td>${t.ci90 ? `[${fmt(t.ci90[0])}, ${fmt(t.ci90[1])}]` : ""}</td>` +
      `<td>${tr ? `${fmt(tr.mean)} ± ${fmt(tr.std)}` : ""}</td>` +
      `<td>${r.status === "error" ? esc(r.error) : esc(r.status)}</td></tr>`;
  });
  box.innerHTML = html + "</tbody></table>";
  box.querySelectorAll("tbody tr").forEach((tr) => {
    tr.addEventListener("click", () => {
      const row = lastRows[Number(tr.dataset.i)];
      if (row.result.status !== "error") select(row);
    });
  });
}

async function select(row) {
  const r = row.result;
  const t = r.tension_kN;
  $("tension").textContent = `${fmt(t.median)} kN`;
  $("interval").textContent = `90 % interval ${fmt(t.ci90[0])} – ${fmt(t.ci90[1])} kN`;
  $("file-name").textContent = `${r.file} · ${r.bolt} · ${r.posterior ? r.posterior.method : ""}`;
  document.querySelectorAll("#files-table tbody tr").forEach((tr) => {
    tr.classList.toggle("sel", lastRows[Number(tr.dataset.i)] === row);
  });
  renderCheck(r);
  clear($("spectrum"));
  clear($("density"));
  if (row.id === undefined) return;
  try {
    const { body } = await api(`/v1/results/${row.id}`);
    if (body.plot) {
      drawSpectrum($("spectrum"), body.plot);
      drawDensity($("density"), body.plot.density, t);
    }
  } catch (e) {
    showError("plots unavailable: " + e.message);
  }
}

function renderCheck(r) {
  const c = $("check");
  const mc = r.model_check;
  c.className = "check-status";
  if (mc && mc.status) {
    c.classList.add(mc.status);
    c.textContent = mc.status === "ok"
      ? "Model check: the recording agrees with the bolt model." + (mc.p_value != null ? ` (p = ${fmt(mc.p_value, 3)})` : "")
      : "Model check: inconsistent — " + (mc.message || "the recording does not agree with the bolt model.");
  } else if (r.status === "warning") {
    c.classList.add("warn");
    c.textContent = "Estimated, with warnings.";
  } else {
    c.classList.add("ok");
    c.textContent = "Estimated without warnings.";
  }
  if (r.tracking && r.tracking.status === "inconsistent") {
    c.textContent += " Tracking: this step is implausible under the tightening model.";
  }
  const ul = $("warnings");
  ul.innerHTML = "";
  for (const w of r.warnings || []) {
    const li = document.createElement("li");
    li.textContent = w;
    ul.appendChild(li);
  }
}

// --- SVG helpers ------------------------------------------------------------------------
function esc(s) {
  return String(s ?? "").replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));
}
function clear(svg) { while (svg.firstChild) svg.removeChild(svg.firstChild); }
function el(svg, name, attrs, text) {
  const e = document.createElementNS(SVG_NS, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  svg.appendChild(e);
  return e;
}
const BOX = { x0: 52, x1: 625, y0: 15, y1: 225 };
function scale(lo, hi, a, b) { const k = (b - a) / ((hi - lo) || 1); return (v) => a + (v - lo) * k; }
function niceTicks(lo, hi, n = 6) {
  const span = hi - lo || 1;
  const step0 = span / n;
  const mag = Math.pow(10, Math.floor(Math.log10(step0)));
  const step = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= step0);
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-9; v += step) out.push(Number(v.toPrecision(10)));
  return out;
}
function axes(svg, sx, sy, xt, yt, xlabel, ylabel) {
  el(svg, "rect", { x: BOX.x0, y: BOX.y0, width: BOX.x1 - BOX.x0, height: BOX.y1 - BOX.y0, fill: "none", stroke: "#d0d5dd" });
  for (const v of xt) {
    el(svg, "line", { x1: sx(v), x2: sx(v), y1: BOX.y1, y2: BOX.y1 + 4, stroke: "#667085" });
    el(svg, "text", { x: sx(v), y: BOX.y1 + 16, "text-anchor": "middle" }, String(v));
  }
  for (const v of yt) {
    el(svg, "line", { x1: BOX.x0 - 4, x2: BOX.x0, y1: sy(v), y2: sy(v), stroke: "#667085" });
    el(svg, "text", { x: BOX.x0 - 6, y: sy(v) + 4, "text-anchor": "end" }, String(v));
  }
  el(svg, "text", { x: (BOX.x0 + BOX.x1) / 2, y: 256, "text-anchor": "middle" }, xlabel);
  el(svg, "text", { x: 12, y: (BOX.y0 + BOX.y1) / 2, "text-anchor": "middle", transform: `rotate(-90 12 ${(BOX.y0 + BOX.y1) / 2})` }, ylabel);
}

function drawSpectrum(svg, plot) {
  clear(svg);
  const f = plot.spectrum.frequency_hz, db = plot.spectrum.db;
  if (!f.length) return;
  const fmax = f[f.length - 1];
  const ymin = Math.max(Math.min(...db), -100);
  const sx = scale(0, fmax, BOX.x0, BOX.x1), sy = scale(ymin, 5, BOX.y1, BOX.y0);
  const [blo, bhi] = plot.band_hz;
  el(svg, "rect", { x: sx(blo), y: BOX.y0, width: Math.max(1, sx(bhi) - sx(blo)), height: BOX.y1 - BOX.y0, fill: "#1f6feb", opacity: 0.08 });
  axes(svg, sx, sy, niceTicks(0, fmax), niceTicks(ymin, 0, 5), "frequency (Hz)", "dB re max");
  const pts = f.map((x, i) => `${sx(x).toFixed(1)},${sy(Math.max(db[i], ymin)).toFixed(1)}`).join(" ");
  el(svg, "polyline", { points: pts, fill: "none", stroke: "#344054", "stroke-width": 0.8 });
  for (const m of plot.modes) {
    const x = sx(m.frequency_hz);
    if (m.bending_mode) {
      el(svg, "line", { x1: x, x2: x, y1: BOX.y0, y2: BOX.y1, stroke: "#d92d20", "stroke-width": 1 });
      el(svg, "path", { d: `M${x - 5},${BOX.y0 + 2} L${x + 5},${BOX.y0 + 2} L${x},${BOX.y0 + 11} Z`, fill: "#d92d20" });
      el(svg, "text", { x: x + 6, y: BOX.y0 + 22, fill: "#d92d20", class: "mode-label" },
        `mode ${m.bending_mode}: ${m.frequency_hz.toFixed(1)} Hz`);
    } else {
      el(svg, "line", { x1: x, x2: x, y1: BOX.y0, y2: BOX.y1, stroke: "#98a2b3", "stroke-dasharray": "2 3" });
    }
  }
}

function drawDensity(svg, dens, t) {
  clear(svg);
  if (!dens) return;
  const x = dens.tension_kN, y = dens.density_per_kN;
  const step = x.length > 1 ? x[1] - x[0] : 1;
  const lo = Math.min(x[0] - step, t.ci90[0]), hi = Math.max(x[x.length - 1] + step, t.ci90[1]);
  const ymax = Math.max(...y) * 1.1 || 1;
  const sx = scale(lo, hi, BOX.x0, BOX.x1), sy = scale(0, ymax, BOX.y1, BOX.y0);
  axes(svg, sx, sy, niceTicks(lo, hi), niceTicks(0, ymax, 4), "tension (kN)", "density (1/kN)");
  const inside = [];
  x.forEach((v, i) => { if (v >= t.ci90[0] && v <= t.ci90[1]) inside.push([v, y[i]]); });
  if (inside.length) {
    const pts = [[t.ci90[0], 0], ...inside, [t.ci90[1], 0]];
    el(svg, "polygon", { points: pts.map(([a, b]) => `${sx(a)},${sy(b)}`).join(" "), fill: "#1f6feb", opacity: 0.25, class: "ci90" });
  }
  const line = [[x[0] - step / 2, 0], ...x.map((v, i) => [v, y[i]]), [x[x.length - 1] + step / 2, 0]];
  el(svg, "polyline", { points: line.map(([a, b]) => `${sx(a)},${sy(b)}`).join(" "), fill: "none", stroke: "#1f6feb", "stroke-width": 1.5 });
  el(svg, "line", { x1: sx(t.median), x2: sx(t.median), y1: BOX.y0, y2: BOX.y1, stroke: "#101828", "stroke-dasharray": "4 3" });
  el(svg, "text", { x: sx(t.median) + 4, y: BOX.y0 + 12 }, `median ${fmt(t.median)} kN`);
}

function drawTrack(svg, results) {
  clear(svg);
  const ok = results.map((r, i) => ({ r, s: r.step ?? i + 1 })).filter((d) => d.r.status !== "error");
  if (!ok.length) return;
  const vals = ok.flatMap((d) => {
    const v = [d.r.tension_kN.ci90[0], d.r.tension_kN.ci90[1]];
    const tr = d.r.tracked_tension_kN;
    if (tr) v.push(tr.mean - 2 * tr.std, tr.mean + 2 * tr.std);
    return v;
  });
  const steps = ok.map((d) => d.s);
  const smin = Math.min(...steps) - 0.5, smax = Math.max(...steps) + 0.5;
  const ylo = Math.min(0, ...vals), yhi = Math.max(...vals) * 1.08 || 1;
  const sx = scale(smin, smax, BOX.x0, BOX.x1), sy = scale(ylo, yhi, BOX.y1, BOX.y0);
  axes(svg, sx, sy, niceTicks(smin + 0.5, smax - 0.5, Math.min(10, steps.length)).filter(Number.isInteger),
    niceTicks(ylo, yhi, 5), "step (or file)", "tension (kN)");
  const tracked = ok.filter((d) => d.r.tracked_tension_kN);
  if (tracked.length > 1) {
    const up = tracked.map((d) => [d.s, d.r.tracked_tension_kN.mean + 2 * d.r.tracked_tension_kN.std]);
    const dn = tracked.map((d) => [d.s, d.r.tracked_tension_kN.mean - 2 * d.r.tracked_tension_kN.std]).reverse();
    el(svg, "polygon", { points: [...up, ...dn].map(([a, b]) => `${sx(a)},${sy(b)}`).join(" "), fill: "#12b76a", opacity: 0.18 });
    el(svg, "polyline", { points: tracked.map((d) => `${sx(d.s)},${sy(d.r.tracked_tension_kN.mean)}`).join(" "), fill: "none", stroke: "#067647", "stroke-width": 1.5 });
  }
  for (const d of ok) {
    const t = d.r.tension_kN;
    el(svg, "line", { x1: sx(d.s), x2: sx(d.s), y1: sy(t.ci90[0]), y2: sy(t.ci90[1]), stroke: "#1f6feb", "stroke-width": 1.5 });
    el(svg, "circle", { cx: sx(d.s), cy: sy(t.median), r: 3.5, fill: "#1f6feb" });
  }
}

// --- history ----------------------------------------------------------------------------
async function loadHistory() {
  try {
    const { body } = await api("/v1/results?limit=20");
    const tb = $("history").querySelector("tbody");
    tb.innerHTML = "";
    for (const rec of body) {
      const r = rec.result || {};
      const t = r.tension_kN;
      const tr = document.createElement("tr");
      tr.innerHTML = `<td>${esc(rec.time.replace("T", " ").slice(0, 19))}</td><td>${esc(rec.name)}</td>` +
        `<td>${esc(rec.bolt)}</td><td>${t ? fmt(t.median) : "error"}</td>` +
        `<td>${t ? `[${fmt(t.ci90[0])}, ${fmt(t.ci90[1])}]` : esc(r.error || "")}</td>` +
        `<td>${esc(rec.model_check || "")}</td>`;
      tb.appendChild(tr);
    }
  } catch (e) {
    if (e.status !== 401) showError("cannot load the history: " + e.message);
  }
}

// --- microphone: Web Audio capture, encoded as 16-bit PCM WAV in the browser -------------
function encodeWav(samples, fs) {
  const n = samples.length;
  const buf = new ArrayBuffer(44 + 2 * n);
  const v = new DataView(buf);
  const str = (o, s) => { for (let i = 0; i < s.length; i++) v.setUint8(o + i, s.charCodeAt(i)); };
  str(0, "RIFF"); v.setUint32(4, 36 + 2 * n, true); str(8, "WAVE");
  str(12, "fmt "); v.setUint32(16, 16, true); v.setUint16(20, 1, true); v.setUint16(22, 1, true);
  v.setUint32(24, fs, true); v.setUint32(28, 2 * fs, true); v.setUint16(32, 2, true);
  v.setUint16(34, 16, true); str(36, "data"); v.setUint32(40, 2 * n, true);
  for (let i = 0; i < n; i++) {
    const s = Math.max(-1, Math.min(1, samples[i]));
    v.setInt16(44 + 2 * i, s < 0 ? s * 0x8000 : s * 0x7fff, true);
  }
  return new Blob([buf], { type: "audio/wav" });
}

async function recordTap() {
  if (!navigator.mediaDevices || !navigator.mediaDevices.getUserMedia) {
    showError("this browser gives no microphone access here (it needs https or localhost)");
    return;
  }
  let stream;
  try {
    stream = await navigator.mediaDevices.getUserMedia({
      audio: { echoCancellation: false, noiseSuppression: false, autoGainControl: false, channelCount: 1 } });
  } catch (e) {
    showError("microphone not available: " + e.message);
    return;
  }
  const ctx = new (window.AudioContext || window.webkitAudioContext)();
  const src = ctx.createMediaStreamSource(stream);
  const proc = ctx.createScriptProcessor(4096, 1, 1);
  const chunks = [];
  proc.onaudioprocess = (ev) => chunks.push(new Float32Array(ev.inputBuffer.getChannelData(0)));
  src.connect(proc);
  proc.connect(ctx.destination);
  const btn = $("record");
  btn.classList.add("on");
  btn.textContent = "recording… tap the bolt now";
  await new Promise((res) => setTimeout(res, RECORD_SECONDS * 1000));
  proc.disconnect(); src.disconnect();
  stream.getTracks().forEach((t) => t.stop());
  const fs = ctx.sampleRate;
  await ctx.close();
  btn.classList.remove("on");
  btn.textContent = "Record a tap (2 s)";
  const n = chunks.reduce((a, c) => a + c.length, 0);
  const all = new Float32Array(n);
  let o = 0;
  for (const c of chunks) { all.set(c, o); o += c.length; }
  const stamp = new Date().toISOString().replace(/[:.]/g, "-").slice(0, 19);
  choose([new File([encodeWav(all, Math.round(fs))], `tap_${stamp}.wav`, { type: "audio/wav" })]);
}

// --- wiring -----------------------------------------------------------------------------
function init() {
  $("token").value = localStorage.getItem("bolt-tension-token") || "";
  $("bolt").addEventListener("change", boltInfo);
  $("files").addEventListener("change", (e) => choose(e.target.files));
  $("estimate").addEventListener("click", estimate);
  $("record").addEventListener("click", recordTap);
  $("refresh").addEventListener("click", loadHistory);
  const drop = $("drop");
  ["dragenter", "dragover"].forEach((t) => drop.addEventListener(t, (e) => { e.preventDefault(); drop.classList.add("over"); }));
  ["dragleave", "drop"].forEach((t) => drop.addEventListener(t, (e) => { e.preventDefault(); drop.classList.remove("over"); }));
  drop.addEventListener("drop", (e) => { if (e.dataTransfer.files.length) choose(e.dataTransfer.files); });
  loadBolts();
  loadHistory();
}
document.addEventListener("DOMContentLoaded", init);
