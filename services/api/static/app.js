// covpath web page: the coverage map, path planning, downloads and map builds, over the public API.
// Plain JavaScript, no build step. State the tests read is kept in window.covpathState.
"use strict";

const PLANNER_COLOURS = {
  straight: "#d62728", agl22: "#ff7f0e", och: "#9467bd", caastar: "#2ca02c", caastar_safe: "#8c564b",
  caa3d: "#1f77b4",
};
const SPARE_COLOURS = ["#e377c2", "#17becf", "#bcbd22", "#7f7f7f"]; // planners registered later
const DEFAULT_TICKED = ["straight", "agl22", "caastar"]; // the planners ticked when the page opens
const SLICE_DB = [-10, 30]; // the slice image's colour range (covpath.plots.SLICE_RANGE_DB)
const OUTAGE_DB = -6;
const PROFILE_SAMPLES = 48; // columns of the profile
const PROFILE_LEVELS = 16; // altitude bands of its sky

// Run fn over items, at most `limit` at a time (the browser's per-host connection limit)
async function pool(items, fn, limit = 6) {
  const out = new Array(items.length);
  let next = 0;
  await Promise.all([...Array(Math.min(limit, items.length)).keys()].map(async () => {
    while (next < items.length) { const i = next++; out[i] = await fn(items[i], i); }
  }));
  return out;
}

const state = {
  maps: [], map: null, sites: [], image: null, plotRect: null,
  start: null, goal: null, clickNext: "start",
  paths: [], drawn: {}, profile: { drawn: {}, surfaceSamples: 0 },
  lastRequest: null, lastError: null, job: null, busy: 0, formats: [],
};
window.covpathState = state;

const $ = (id) => document.getElementById(id);

// -- API access ---------------------------------------------------------------------------------------------
function apiKey() { return localStorage.getItem("covpath.apiKey") || ""; }

class ApiError extends Error {
  constructor(status, problem) {
    super(problem.title || `HTTP ${status}`);
    this.status = status;
    this.problem = problem;
  }
}

async function api(path, opts = {}) {
  const headers = Object.assign({}, opts.headers || {});
  if (apiKey()) headers["X-API-Key"] = apiKey();
  if (opts.json !== undefined) {
    headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(opts.json);
  }
  let r;
  try {
    r = await fetch(path, { method: opts.method || "GET", headers, body: opts.body });
  } catch (e) {
    throw new ApiError(0, { title: "The service cannot be reached", detail: String(e) });
  }
  if (!r.ok) {
    let problem;
    const text = await r.text();
    try { problem = JSON.parse(text); } catch (e) { problem = { title: `HTTP ${r.status}`, detail: text.slice(0, 300) }; }
    throw new ApiError(r.status, problem);
  }
  return r;
}

const apiJson = async (path, opts) => (await api(path, opts)).json();

// -- errors ---------------------------------------------------------------------------------------------
function fieldText(p) {
  if (!p.field) return "";
  return ` (field: ${p.field})`;
}

function showError(err, context) {
  const p = err instanceof ApiError ? err.problem : { title: "Error", detail: String(err) };
  const title = (context ? context + ": " : "") + (p.title || "Error");
  let detail = p.reason || p.detail || "";
  if (Array.isArray(p.detail)) detail = p.detail.map((d) => d.msg || JSON.stringify(d)).join("; ");
  if (p.status === 401 || p.status === 403) detail += " Enter a valid API key at the top of the page.";
  $("error-title").textContent = title;
  $("error-detail").textContent = detail + fieldText(p);
  $("error").hidden = false;
  state.lastError = { status: err.status || null, title: p.title, detail, field: p.field || null, code: p.code || null };
}

function clearError() { $("error").hidden = true; state.lastError = null; }

async function guarded(context, fn) {
  state.busy++;
  try { return await fn(); } catch (e) { showError(e, context); return undefined; } finally { state.busy--; }
}

// -- colours ---------------------------------------------------------------------------------------------
const VIRIDIS = [[68, 1, 84], [72, 40, 120], [62, 74, 137], [49, 104, 142], [38, 130, 142], [31, 158, 137],
  [53, 183, 121], [109, 205, 89], [180, 222, 44], [253, 231, 37]];
function viridis(t) {
  t = Math.max(0, Math.min(1, t)) * (VIRIDIS.length - 1);
  const i = Math.min(Math.floor(t), VIRIDIS.length - 2), f = t - i;
  const c = VIRIDIS[i].map((v, k) => Math.round(v + f * (VIRIDIS[i + 1][k] - v)));
  return `rgb(${c[0]},${c[1]},${c[2]})`;
}
const sinrColour = (db) => viridis((db - SLICE_DB[0]) / (SLICE_DB[1] - SLICE_DB[0]));

// -- maps -----------------------------------------------------------------------------------------------
async function loadMaps(select) {
  await guarded("Listing maps", async () => {
    const doc = await apiJson("/v1/maps");
    state.maps = doc.maps;
    const sel = $("map-select");
    const keep = select || sel.value;
    sel.innerHTML = "";
    for (const m of doc.maps) {
      const o = document.createElement("option");
      o.value = m.map_id;
      o.textContent = `${m.city} ${m.map_id} (${m.bands.join(", ")})`;
      sel.appendChild(o);
    }
    if (!doc.maps.length) { $("map-status").textContent = "No map yet: build one below."; return; }
    sel.value = doc.maps.some((m) => m.map_id === keep) ? keep : doc.maps[0].map_id;
    await selectMap(sel.value);
  });
}

async function selectMap(mapId) {
  await guarded("Loading the map", async () => {
    const info = await apiJson(`/v1/maps/${mapId}`);
    state.map = info;
    state.paths = []; state.drawn = {}; state.profile = { drawn: {}, surfaceSamples: 0 };
    renderTable();
    const bandSel = $("band-select");
    bandSel.innerHTML = "";
    for (const b of info.bands) {
      const o = document.createElement("option");
      o.value = o.textContent = b.id;
      bandSel.appendChild(o);
    }
    const slider = $("agl");
    slider.max = String(Math.floor(info.vertical.top_agl));
    if (Number(slider.value) > info.vertical.top_agl) slider.value = slider.max;
    $("agl-value").textContent = slider.value;
    try {
      state.sites = (await apiJson(`/v1/ui/maps/${mapId}/sites`)).sites;
    } catch (e) { state.sites = []; }
    const [x0, y0, x1, y1] = info.bounds.bbox;
    $("map-status").textContent = `${info.city}: x ${x0}..${x1}, y ${y0}..${y1} (EPSG:${info.bounds.crs_epsg}), ` +
      `${state.sites.length} sites, top ${info.vertical.top_agl} m AGL`;
    await loadSlice();
  });
}

async function loadSlice() {
  if (!state.map) return;
  const band = $("band-select").value, agl = $("agl").value;
  await guarded("Loading the slice", async () => {
    const r = await api(`/v1/maps/${state.map.map_id}/slice.png?band=${encodeURIComponent(band)}&agl=${agl}`);
    const url = URL.createObjectURL(await r.blob());
    const img = new Image();
    await new Promise((ok, fail) => { img.onload = ok; img.onerror = fail; img.src = url; });
    state.image = img;
    state.plotRect = findPlotRect(img);
    state.slice = { band, agl: Number(agl) };
    drawMap();
  });
}

// The slice PNG is a matplotlib figure (title, axes, colour bar): find the image's axes box, the
// rectangle framed by the black spines, so that map coordinates land on the right pixels.
function findPlotRect(img) {
  const c = document.createElement("canvas");
  c.width = img.width; c.height = img.height;
  const g = c.getContext("2d");
  g.drawImage(img, 0, 0);
  const d = g.getImageData(0, 0, c.width, c.height).data;
  const W = c.width, H = c.height;
  const dark = (x, y) => { const i = 4 * (y * W + x); return d[i] < 60 && d[i + 1] < 60 && d[i + 2] < 60; };
  const groups = (counts, limit) => {
    const out = [];
    counts.forEach((n, i) => {
      if (n < limit) return;
      const last = out[out.length - 1];
      if (last && i - last[1] <= 2) last[1] = i; else out.push([i, i]);
    });
    return out;
  };
  const cols = new Array(W).fill(0);
  for (let x = 0; x < W; x++) for (let y = 0; y < H; y++) if (dark(x, y)) cols[x]++;
  const cg = groups(cols, 0.4 * H);
  const fallback = { x: 0, y: 0, w: W, h: H, detected: false };
  if (cg.length < 2) return fallback;
  const left = cg[0][1] + 1, right = cg[1][0] - 1;
  const rows = new Array(H).fill(0);
  for (let y = 0; y < H; y++) for (let x = left; x <= right; x++) if (dark(x, y)) rows[y]++;
  const rg = groups(rows, 0.8 * (right - left + 1));
  if (rg.length < 2 || right - left < 20) return fallback;
  const top = rg[0][1] + 1, bottom = rg[rg.length - 1][0] - 1;
  return { x: left, y: top, w: right - left + 1, h: bottom - top + 1, detected: true };
}

function toCanvas(x, y) {
  const [x0, y0, x1, y1] = state.map.bounds.bbox, r = state.plotRect;
  return [r.x + (x - x0) / (x1 - x0) * r.w, r.y + (y1 - y) / (y1 - y0) * r.h];
}

function fromCanvas(px, py) {
  const [x0, y0, x1, y1] = state.map.bounds.bbox, r = state.plotRect;
  return [x0 + (px - r.x) / r.w * (x1 - x0), y1 - (py - r.y) / r.h * (y1 - y0)];
}

// GeoJSON lon/lat -> map x/y: linear in the map's lon/lat box (small areas: well under a pixel of error)
function lonlatToXY(lon, lat) {
  const b = state.map.bounds;
  if (!b.bbox_lonlat) return [lon, lat];
  const [x0, y0, x1, y1] = b.bbox, [w, s, e, n] = b.bbox_lonlat;
  return [x0 + (lon - w) / (e - w) * (x1 - x0), y0 + (lat - s) / (n - s) * (y1 - y0)];
}

function drawMap() {
  const cv = $("map-canvas"), g = cv.getContext("2d");
  if (!state.image) return;
  cv.width = state.image.width; cv.height = state.image.height;
  g.drawImage(state.image, 0, 0);
  g.save();
  const r = state.plotRect;
  g.beginPath(); g.rect(r.x, r.y, r.w, r.h); g.clip();
  // sites and their sector directions (clockwise from grid north)
  const [x0, , x1] = state.map.bounds.bbox;
  const len = Math.max(12, 0.08 * r.w);
  for (const s of state.sites) {
    const [px, py] = toCanvas(s.x, s.y);
    g.strokeStyle = "#19d3f3"; g.lineWidth = 2;
    for (const az of s.azimuths_deg) {
      const a = az * Math.PI / 180;
      g.beginPath(); g.moveTo(px, py); g.lineTo(px + len * Math.sin(a), py - len * Math.cos(a)); g.stroke();
    }
    g.fillStyle = "#19d3f3"; g.strokeStyle = "#000"; g.lineWidth = 1;
    g.beginPath(); g.arc(px, py, 5, 0, 2 * Math.PI); g.fill(); g.stroke();
    g.fillStyle = "#fff"; g.font = "11px sans-serif"; g.fillText(s.id, px + 7, py - 6);
  }
  void x0; void x1;
  // paths (all follow the start -> goal line in plan view; drawn with a small offset to tell them apart)
  state.drawn = {};
  state.paths.forEach((p, k) => {
    const pts = p.feature.geometry.coordinates.map(([lon, lat]) => toCanvas(...lonlatToXY(lon, lat)));
    const off = (k - (state.paths.length - 1) / 2) * 3;
    g.strokeStyle = PLANNER_COLOURS[p.planner] || "#000"; g.lineWidth = 2.5;
    g.beginPath();
    pts.forEach(([px, py], i) => (i ? g.lineTo(px + off, py + off) : g.moveTo(px + off, py + off)));
    g.stroke();
    state.drawn[p.planner] = pts.length;
  });
  // start and goal markers
  const mark = (pos, label, colour) => {
    if (!pos) return;
    const [px, py] = toCanvas(pos.x, pos.y);
    g.fillStyle = colour; g.strokeStyle = "#fff"; g.lineWidth = 2;
    g.beginPath(); g.arc(px, py, 7, 0, 2 * Math.PI); g.fill(); g.stroke();
    g.fillStyle = "#fff"; g.font = "bold 10px sans-serif"; g.fillText(label, px - 3, py + 4);
  };
  mark(state.start, "S", "#1f3fbf");
  mark(state.goal, "G", "#c0148c");
  g.restore();
}

function onMapClick(ev) {
  if (!state.map || !state.plotRect) return;
  const cv = $("map-canvas"), box = cv.getBoundingClientRect();
  const px = (ev.clientX - box.left) * cv.width / box.width, py = (ev.clientY - box.top) * cv.height / box.height;
  const r = state.plotRect;
  if (px < r.x || px > r.x + r.w || py < r.y || py > r.y + r.h) return;
  const [x, y] = fromCanvas(px, py).map((v) => Math.round(v * 10) / 10);
  const which = state.clickNext;
  $(`${which}-x`).value = x; $(`${which}-y`).value = y;
  state[which] = { x, y };
  state.clickNext = which === "start" ? "goal" : "start";
  $("click-hint").textContent = which === "start" ? "Now click the goal." : "Click Plan (or click again for a new start).";
  drawMap();
}

// -- planning ---------------------------------------------------------------------------------------------
function position(which) {
  const num = (id) => { const v = $(id).value.trim(); return v === "" ? null : Number(v); };
  const p = { x: num(`${which}-x`), y: num(`${which}-y`) };
  const agl = num(`${which}-agl`);
  if (agl !== null) p.agl = agl;
  return p;
}

function pathRequest(planner) {
  return { map: state.map.map_id, band: $("band-select").value, planner, start: position("start"), goal: position("goal") };
}

async function planOne(body, format) {
  let r = await api(`/v1/paths${format ? "?format=" + format : ""}`, { method: "POST", json: body });
  if (r.status === 201) { // not ready within the server's wait: poll the job
    const loc = r.headers.get("Location");
    for (;;) {
      const job = await apiJson(loc);
      if (job.status === "successful") { r = await api(`${loc}/results`); break; }
      if (job.status === "failed" || job.status === "dismissed") {
        throw new ApiError(422, job.error || { title: "Planning failed", detail: job.message });
      }
      await new Promise((ok) => setTimeout(ok, 300));
    }
    if (format) r = await api(`/v1/paths?format=${format}`, { method: "POST", json: body });
  }
  return r;
}

async function plan() {
  if (!state.map) { showError(new Error("select or build a map first"), "Planning"); return; }
  const planners = [...document.querySelectorAll("input[name=planner]:checked")].map((e) => e.value);
  if (!planners.length) { showError(new Error("pick at least one planner"), "Planning"); return; }
  clearError();
  $("plan").disabled = true;
  $("plan-status").textContent = "planning...";
  state.planning = true;
  const s = position("start"), g = position("goal");
  state.start = s.x !== null && s.y !== null ? s : null;
  state.goal = g.x !== null && g.y !== null ? g : null;
  state.lastRequest = pathRequest(planners[0]);
  try {
    const results = await Promise.allSettled(planners.map(async (planner) => {
      const body = pathRequest(planner);
      const feature = await (await planOne(body)).json();
      return { planner, body, feature, metrics: feature.properties.metrics };
    }));
    state.paths = results.filter((x) => x.status === "fulfilled").map((x) => x.value);
    const failed = results.filter((x) => x.status === "rejected");
    if (failed.length) showError(failed[0].reason, "Planning");
    renderTable();
    drawMap();
    await drawProfile();
    $("plan-status").textContent = `${state.paths.length} of ${planners.length} planned`;
  } finally {
    $("plan").disabled = false;
    state.planning = false;
  }
}

const fmt = (v, d) => (v === null || v === undefined || Number.isNaN(v) ? "-" : Number(v).toFixed(d));

function renderTable() {
  const tb = document.querySelector("#metrics tbody");
  tb.innerHTML = "";
  for (const p of state.paths) {
    const m = p.metrics, tr = document.createElement("tr");
    tr.dataset.planner = p.planner;
    const outages = m.outage_lengths_m.length ? m.outage_lengths_m.map((v) => fmt(v, 1)).join(", ") : "none";
    const cells = [fmt(m.mean_sinr_db, 2), fmt(m.outage_probability, 3), outages, fmt(m.length_m, 1), String(m.handovers)];
    const name = document.createElement("td");
    name.innerHTML = `<span class="swatch" style="background:${PLANNER_COLOURS[p.planner] || "#000"}"></span>`;
    name.appendChild(document.createTextNode(p.planner));
    tr.appendChild(name);
    cells.forEach((c, i) => {
      const td = document.createElement("td");
      td.textContent = c;
      td.dataset.metric = ["mean_sinr_db", "outage_probability", "outage_lengths_m", "length_m", "handovers"][i];
      tr.appendChild(td);
    });
    const dl = document.createElement("td");
    for (const f of state.formats) {
      const format = f.name;
      const b = document.createElement("button");
      b.type = "button"; b.textContent = f.extension; b.title = f.label; b.className = `download-${format}`;
      b.addEventListener("click", () => download(p, format));
      dl.appendChild(b);
    }
    tr.appendChild(dl);
    tb.appendChild(tr);
  }
}

async function download(p, format) {
  await guarded("Download", async () => {
    const ext = (state.formats.find((f) => f.name === format) || { extension: `.${format}` }).extension;
    let blob, name = `covpath-${p.planner}${ext}`;
    if (format === "geojson") {
      blob = new Blob([JSON.stringify(p.feature, null, 1)], { type: "application/geo+json" });
    } else {
      const r = await planOne(p.body, format);
      const cd = r.headers.get("Content-Disposition") || "";
      const m = cd.match(/filename="([^"]+)"/);
      if (m) name = m[1];
      blob = await r.blob();
    }
    const a = document.createElement("a");
    a.href = URL.createObjectURL(blob); a.download = name;
    document.body.appendChild(a); a.click(); a.remove();
    state.lastDownload = name;
  });
}

// -- the profile: distance along start -> goal against altitude; surfaces dark, the air by SINR ----------
async function drawProfile() {
  const cv = $("profile-canvas"), g = cv.getContext("2d");
  const W = cv.width, H = cv.height, L = 60, R = 20, T = 16, B = 40;
  g.clearRect(0, 0, W, H);
  state.profile = { drawn: {}, surfaceSamples: 0 };
  if (!state.paths.length) return;
  const lines = state.paths.map((p) => {
    const xy = p.feature.geometry.coordinates.map(([lon, lat]) => lonlatToXY(lon, lat));
    const pr = p.feature.properties;
    let d = 0;
    const dist = xy.map((q, i) => (i ? (d += Math.hypot(q[0] - xy[i - 1][0], q[1] - xy[i - 1][1])) : 0));
    return { planner: p.planner, dist, amsl: pr.amsl, agl: pr.agl, sinr: pr.sinr_db, xy };
  });
  const first = lines[0], a = first.xy[0], b = first.xy[first.xy.length - 1];
  const span = Math.max(1, Math.hypot(b[0] - a[0], b[1] - a[1]));
  // the surface (buildings) along the line, then the SINR of the air above it, from point queries
  const band = state.paths[0].body.band, mid = state.map.map_id;
  const vtop = state.map.vertical.z_max_amsl;
  const at = (t) => [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
  const point = (x, y, agl) =>
    apiJson(`/v1/maps/${mid}/point?band=${encodeURIComponent(band)}&x=${x.toFixed(2)}&y=${y.toFixed(2)}&agl=${agl}`);
  const samples = await pool([...Array(PROFILE_SAMPLES).keys()], async (i) => {
    const t = (i + 0.5) / PROFILE_SAMPLES, [x, y] = at(t);
    try { const r = await point(x, y, 0); return { t, ground: r.ground, surface: r.surface }; } catch (e) { return null; }
  });
  const ok = samples.filter(Boolean);
  state.profile.surfaceSamples = ok.length;
  let zlo = Infinity, zhi = -Infinity;
  for (const l of lines) for (let i = 0; i < l.amsl.length; i++) {
    zlo = Math.min(zlo, l.amsl[i] - l.agl[i]); zhi = Math.max(zhi, l.amsl[i]);
  }
  for (const s of ok) { zlo = Math.min(zlo, s.ground); zhi = Math.max(zhi, s.surface); }
  zlo = Math.floor(zlo - 2); zhi = Math.min(vtop, Math.ceil(zhi + 10));
  const dz = (zhi - zlo) / PROFILE_LEVELS;
  const cells = [];
  for (const s of ok) for (let k = 0; k < PROFILE_LEVELS; k++) {
    const z = zlo + (k + 0.5) * dz;
    const zq = Math.max(z, s.surface + 0.5); // a band cut by a roof: the air just above it
    if (z + dz / 2 > s.surface && zq - s.ground <= state.map.vertical.top_agl) cells.push({ s, k, z, zq });
  }
  const sky = await pool(cells, async (c) => {
    const [x, y] = at(c.s.t);
    try { return { ...c, sinr: (await point(x, y, Math.round((c.zq - c.s.ground) * 10) / 10)).sinr_db }; } catch (e) { return null; }
  });
  state.profile.skyCells = sky.filter(Boolean).length;
  const dmax = Math.max(...lines.map((l) => l.dist[l.dist.length - 1]), span);
  const X = (dd) => L + dd / dmax * (W - L - R), Y = (z) => T + (zhi - z) / (zhi - zlo) * (H - T - B);
  // the sky coloured by SINR, buildings dark, the ground brown
  g.fillStyle = "#dfe7f1"; g.fillRect(L, T, W - L - R, H - T - B);
  const step = span / PROFILE_SAMPLES;
  for (const c of sky) {
    if (!c || c.sinr === null || c.sinr === undefined) continue;
    const d0 = c.s.t * span - step / 2;
    g.fillStyle = sinrColour(c.sinr);
    g.fillRect(X(d0), Y(c.z + dz / 2), X(d0 + step) - X(d0) + 1, Y(c.z - dz / 2) - Y(c.z + dz / 2) + 1);
  }
  g.fillStyle = "#2b2b2b";
  for (const s of ok) {
    const d0 = s.t * span - step / 2;
    g.fillRect(X(d0), Y(s.surface), X(d0 + step) - X(d0) + 1, Y(zlo) - Y(s.surface));
  }
  g.fillStyle = "#6b5a45"; // the ground under the nodes
  g.beginPath(); g.moveTo(X(0), Y(zlo));
  first.dist.forEach((dd, i) => g.lineTo(X(dd), Y(first.amsl[i] - first.agl[i])));
  g.lineTo(X(first.dist[first.dist.length - 1]), Y(zlo)); g.closePath(); g.fill();
  // paths: planner colour on a white halo, nodes in outage ringed red
  for (const l of lines) {
    const trace = () => {
      g.beginPath();
      l.dist.forEach((dd, i) => (i ? g.lineTo(X(dd), Y(l.amsl[i])) : g.moveTo(X(dd), Y(l.amsl[i]))));
      g.stroke();
    };
    g.strokeStyle = "rgba(255,255,255,0.9)"; g.lineWidth = 5; trace();
    g.strokeStyle = PLANNER_COLOURS[l.planner] || "#000"; g.lineWidth = 2.5; trace();
    g.strokeStyle = "#e00"; g.lineWidth = 1;
    l.dist.forEach((dd, i) => {
      if (l.sinr[i] <= OUTAGE_DB) { g.beginPath(); g.arc(X(dd), Y(l.amsl[i]), 3, 0, 2 * Math.PI); g.stroke(); }
    });
    state.profile.drawn[l.planner] = l.dist.length;
  }
  // axes and legend
  g.strokeStyle = "#333"; g.lineWidth = 1; g.strokeRect(L, T, W - L - R, H - T - B);
  g.fillStyle = "#333"; g.font = "11px sans-serif";
  for (let k = 0; k <= 5; k++) {
    const z = zlo + k * (zhi - zlo) / 5, dd = k * dmax / 5;
    g.fillText(z.toFixed(0), L - 26, Y(z) + 4);
    g.fillText(dd.toFixed(0), X(dd) - 8, H - B + 14);
  }
  g.save(); g.translate(14, T + (H - T - B) / 2 + 50); g.rotate(-Math.PI / 2);
  g.fillText("altitude AMSL (m)", 0, 0); g.restore();
  g.fillText("distance along start -> goal (m)", W / 2 - 80, H - 8);
  g.fillStyle = "rgba(255,255,255,0.85)";
  g.fillRect(L + 4, T + 4, 90 * lines.length + 4, 14);
  g.fillRect(W - R - 300, T + 4, 296, 26);
  let lx = L + 10;
  for (const l of lines) {
    g.fillStyle = PLANNER_COLOURS[l.planner] || "#000"; g.fillRect(lx, T + 8, 14, 4);
    g.fillStyle = "#111"; g.fillText(l.planner, lx + 18, T + 14); lx += 90;
  }
  for (let k = 0; k <= 40; k++) { g.fillStyle = viridis(k / 40); g.fillRect(W - R - 210 + 5 * k, T + 7, 5, 8); }
  g.fillStyle = "#111";
  g.fillText(`SINR ${SLICE_DB[0]} dB`, W - R - 292, T + 15);
  g.fillText(`${SLICE_DB[1]} dB`, W - R - 34, T + 27);
  g.fillText("dark: buildings, brown: ground", W - R - 210, T + 27);
}

// -- cities and builds --------------------------------------------------------------------------------------
async function loadCities(select) {
  await guarded("Listing cities", async () => {
    const doc = await apiJson("/v1/cities");
    const sel = $("city-select");
    sel.innerHTML = "";
    for (const c of doc.cities) {
      const o = document.createElement("option");
      o.value = c.builtin ? "demo" : c.id;
      o.textContent = `${c.name} (${c.builtin ? "built-in" : c.id}, ${c.sites} sites)`;
      sel.appendChild(o);
    }
    if (select) sel.value = select;
  });
}

async function uploadCity(ev) {
  ev.preventDefault();
  clearError();
  const form = new FormData(ev.target);
  for (const [k, v] of [...form.entries()]) if ((v instanceof File && !v.size) || v === "") form.delete(k);
  await guarded("Uploading the city", async () => {
    const doc = await apiJson("/v1/cities", { method: "POST", body: form });
    $("build-status").textContent = `city ${doc.name} stored as ${doc.id}`;
    await loadCities(doc.id);
  });
}

async function buildMap() {
  clearError();
  const body = { city: $("city-select").value || "demo", antenna: $("build-antenna").value,
    bands: $("build-bands").value.split(",").map((s) => s.trim()).filter(Boolean) };
  await guarded("Building the map", async () => {
    const r = await api("/v1/maps", { method: "POST", json: body });
    const doc = await r.json();
    if (r.status === 200) { $("build-status").textContent = `already built: ${doc.map_id}`; await loadMaps(doc.map_id); return; }
    const loc = r.headers.get("Location");
    state.job = { id: doc.jobID, status: doc.status, progress: doc.progress };
    for (;;) {
      const job = await apiJson(loc);
      state.job = { id: job.jobID, status: job.status, progress: job.progress };
      $("build-progress").value = job.progress;
      const tiles = job.tiles ? `, tiles ${job.tiles.done}/${job.tiles.total}` : "";
      $("build-status").textContent = `${job.status} ${job.progress} %${tiles}`;
      if (job.status === "successful") { await loadMaps(job.mapID); return; }
      if (job.status === "failed" || job.status === "dismissed") {
        throw new ApiError(422, job.error || { title: `The build ${job.status}`, detail: job.message });
      }
      await new Promise((ok) => setTimeout(ok, 400));
    }
  });
}

// -- planners and formats: the core's registries (GET /v1/planners, /v1/formats) ---------------------------
async function loadCatalog() {
  await guarded("Listing planners", async () => {
    const [pl, fm] = await Promise.all([apiJson("/v1/planners"), apiJson("/v1/formats")]);
    state.formats = fm.formats;
    const box = $("planners");
    box.querySelectorAll("label").forEach((l) => l.remove());
    pl.planners.forEach((p, i) => {
      if (!PLANNER_COLOURS[p.name]) PLANNER_COLOURS[p.name] = SPARE_COLOURS[i % SPARE_COLOURS.length];
      const label = document.createElement("label");
      label.title = `${p.label}: ${p.summary}`;
      const input = document.createElement("input");
      input.type = "checkbox"; input.name = "planner"; input.value = p.name;
      input.checked = DEFAULT_TICKED.includes(p.name);
      label.appendChild(input);
      label.appendChild(document.createTextNode(` ${p.name}`));
      box.appendChild(label);
    });
  });
}

// -- wiring ---------------------------------------------------------------------------------------------
function init() {
  $("api-key").value = apiKey();
  $("save-key").addEventListener("click", async () => {
    localStorage.setItem("covpath.apiKey", $("api-key").value.trim());
    clearError();
    await loadCatalog(); await loadCities(); await loadMaps();
  });
  $("error-close").addEventListener("click", clearError);
  $("refresh-maps").addEventListener("click", () => loadMaps());
  $("map-select").addEventListener("change", (e) => selectMap(e.target.value));
  $("band-select").addEventListener("change", loadSlice);
  $("agl").addEventListener("input", () => { $("agl-value").textContent = $("agl").value; });
  $("agl").addEventListener("change", loadSlice);
  $("map-canvas").addEventListener("click", onMapClick);
  $("plan").addEventListener("click", plan);
  $("city-form").addEventListener("submit", uploadCity);
  $("build").addEventListener("click", buildMap);
  Promise.all([loadCatalog(), loadCities(), loadMaps()]).then(() => { state.ready = true; });
}

document.addEventListener("DOMContentLoaded", init);
