// covpath web page: the coverage map (Leaflet, tiles from the API), path planning, the full-resolution
// profile, downloads and map builds, over the public API. Plain JavaScript, no build step; the libraries
// are vendored under /static/vendor. State the tests read is kept in window.covpathState.
"use strict";

const PLANNER_COLOURS = {
  straight: "#d62728", agl22: "#ff7f0e", och: "#9467bd", caastar: "#2ca02c", caastar_safe: "#8c564b",
  caa3d: "#1f77b4",
};
const SPARE_COLOURS = ["#e377c2", "#17becf", "#bcbd22", "#7f7f7f"]; // planners registered later
const DEFAULT_TICKED = ["straight", "agl22", "caastar"]; // the planners ticked when the page opens
const OUTAGE_DB = -6;
const OUTAGE_RGB = [220, 20, 20]; // the outage layer's red (covpath.tiles)
const SECTOR_SPOKE_M = 60; // length of a sector's direction mark on the map

const state = {
  maps: [], map: null, sites: [], tiles: null, band: null,
  start: null, goal: null, clickNext: "start",
  paths: [], drawn: {}, profile: { drawn: {}, samples: 0 },
  lastRequest: null, lastError: null, job: null, busy: 0, formats: [], tilesLoaded: 0,
};
window.covpathState = state;
const leaf = { map: null, base: null, data: null, sites: null, paths: null, marks: null, zones: null, check: null,
  fleet: null, fleetNow: null };
window.covpathLeaflet = leaf;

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
  return VIRIDIS[i].map((v, k) => Math.round(v + f * (VIRIDIS[i + 1][k] - v)));
}
const sinrRange = () => (state.tiles ? state.tiles.sinr_range_db : [-10, 30]);
const sinrRgb = (db) => viridis((db - sinrRange()[0]) / (sinrRange()[1] - sinrRange()[0]));
const css = (rgb) => `rgb(${rgb[0]},${rgb[1]},${rgb[2]})`;

// -- the Leaflet map ------------------------------------------------------------------------------------------
function initMap() {
  leaf.map = L.map("map", { zoomSnap: 1, maxZoom: 22 }); // whole zooms: unscaled tiles, no seams
  leaf.map.attributionControl.setPrefix("Leaflet");
  leaf.sites = L.layerGroup().addTo(leaf.map);
  leaf.paths = L.layerGroup().addTo(leaf.map);
  leaf.marks = L.layerGroup().addTo(leaf.map);
  leaf.zones = L.layerGroup().addTo(leaf.map);
  leaf.check = L.layerGroup().addTo(leaf.map);
  leaf.fleet = L.layerGroup().addTo(leaf.map);
  leaf.fleetNow = L.layerGroup().addTo(leaf.map);
  leaf.map.setView([0, 0], 2);
  leaf.map.on("click", onMapClick);
  leaf.map.on("mousemove", (e) => {
    $("cursor").textContent = `lon ${e.latlng.lng.toFixed(6)}, lat ${e.latlng.lat.toFixed(6)}`;
  });
}

function tileUrl(layer) {
  const q = layer === "hillshade" ? "" : `?band=${encodeURIComponent(state.band)}&agl=${$("agl").value}`;
  return `/v1/maps/${state.map.map_id}/tiles/${layer}/{z}/{x}/{y}.png${q}`;
}

// Leaflet loads tiles with <img>, which cannot send the X-API-Key header: fetch them instead.
// (A tile's object URL is released when Leaflet unloads the tile, not on load: Chrome may decode it again.)
const KeyedTiles = L.TileLayer.extend({
  initialize(url, options) {
    L.TileLayer.prototype.initialize.call(this, url, options);
    this.on("tileunload", (e) => { if (e.tile.src.startsWith("blob:")) URL.revokeObjectURL(e.tile.src); });
  },
  createTile(coords, done) {
    const img = document.createElement("img");
    img.alt = "";
    api(this.getTileUrl(coords)).then((r) => r.blob()).then((b) => {
      img.onload = () => { state.tilesLoaded++; done(null, img); };
      img.src = URL.createObjectURL(b);
    }).catch((e) => done(e, img));
    return img;
  },
});

function bboxLatLng() {
  const [w, s, e, n] = state.map.bounds.bbox_lonlat;
  return L.latLngBounds([s, w], [n, e]);
}

// The relief basemap (per map) and the data layer (per map, band, layer and height) as tile layers.
function setBaseLayer() {
  if (leaf.base) { leaf.map.removeLayer(leaf.base); leaf.base = null; }
  if (!state.map || !state.tiles) return;
  leaf.base = new KeyedTiles(tileUrl("hillshade"), { maxZoom: 22, maxNativeZoom: state.tiles.maxzoom,
    bounds: bboxLatLng().pad(0.5), attribution: "relief: the city's DSM" }).addTo(leaf.map);
  leaf.base.setZIndex(1);
}

function setDataLayer() {
  if (leaf.data) { leaf.map.removeLayer(leaf.data); leaf.data = null; }
  state.layer = null;
  if (!state.map || !state.tiles) return;
  const t = state.tiles, layer = $("layer-select").value;
  leaf.data = new KeyedTiles(tileUrl(layer), { maxZoom: 22, maxNativeZoom: t.maxzoom, minNativeZoom: t.minzoom,
    minZoom: Math.max(0, t.minzoom - 2), bounds: bboxLatLng(), opacity: Number($("opacity").value) / 100,
    attribution: `covpath ${state.band}` }).addTo(leaf.map);
  leaf.data.setZIndex(2);
  state.layer = { layer, band: state.band, agl: Number($("agl").value) };
  drawLegend();
}

function drawLegend() {
  const box = $("legend"), layer = $("layer-select").value;
  box.innerHTML = "";
  const label = (text) => { const s = document.createElement("span"); s.textContent = text; box.appendChild(s); };
  if (layer === "sinr") {
    const [lo, hi] = sinrRange();
    const stops = [...Array(11).keys()].map((k) => css(viridis(k / 10))).join(",");
    label(`SINR ${lo} dB`);
    const bar = document.createElement("span");
    bar.className = "bar"; bar.style.background = `linear-gradient(to right, ${stops})`;
    box.appendChild(bar);
    label(`${hi} dB, at ${$("agl").value} m AGL; clear: inside buildings`);
  } else if (layer === "outage") {
    const sw = document.createElement("span");
    sw.className = "swatch"; sw.style.background = css(OUTAGE_RGB);
    box.appendChild(sw);
    label(`outage (SINR <= ${OUTAGE_DB} dB) at ${$("agl").value} m AGL`);
  } else {
    label(`one colour per serving cell, at ${$("agl").value} m AGL`);
  }
}

// metres east/north -> degrees around a latitude (for short marks only)
function offsetLatLng(lat, lon, east, north) {
  const m = 111320;
  return [lat + north / m, lon + east / (m * Math.cos(lat * Math.PI / 180))];
}

function drawSites() {
  leaf.sites.clearLayers();
  const sectored = state.map && state.map.antenna.kind === "sector3";
  for (const s of state.sites) {
    if (s.lat === null) continue;
    if (sectored) {
      for (const az of s.azimuths_deg) {
        const a = az * Math.PI / 180;
        const end = offsetLatLng(s.lat, s.lon, SECTOR_SPOKE_M * Math.sin(a), SECTOR_SPOKE_M * Math.cos(a));
        L.polyline([[s.lat, s.lon], end], { color: "#19d3f3", weight: 2, interactive: false }).addTo(leaf.sites);
      }
    }
    L.circleMarker([s.lat, s.lon], { radius: 5, color: "#000", weight: 1, fillColor: "#19d3f3", fillOpacity: 1 })
      .bindTooltip(`${s.id}: ${s.height_agl} m above ground`).addTo(leaf.sites);
  }
}

function drawMarks() {
  leaf.marks.clearLayers();
  const mark = (pos, label, colour) => {
    if (!pos) return;
    L.circleMarker([pos.lat, pos.lon], { radius: 8, color: "#fff", weight: 2, fillColor: colour, fillOpacity: 1 })
      .bindTooltip(label, { permanent: true, direction: "right", offset: [8, 0] }).addTo(leaf.marks);
  };
  mark(state.start, "start", "#1f3fbf");
  mark(state.goal, "goal", "#c0148c");
}

// Paths in planner colours, the first drawn widest so that overlapping ones stay visible; legs whose both
// nodes are in outage drawn over them in red.
function drawPaths() {
  leaf.paths.clearLayers();
  state.drawn = {};
  const n = state.paths.length;
  state.paths.forEach((p, k) => {
    const c = p.feature.geometry.coordinates, sinr = p.feature.properties.sinr_db;
    const ll = c.map(([lon, lat]) => [lat, lon]);
    L.polyline(ll, { color: "#fff", weight: 3 + 2 * (n - k) + 2, opacity: 0.7, interactive: false }).addTo(leaf.paths);
    L.polyline(ll, { color: PLANNER_COLOURS[p.planner] || "#000", weight: 3 + 2 * (n - k) })
      .bindTooltip(p.planner).addTo(leaf.paths);
    const legs = [];
    for (let i = 1; i < ll.length; i++) if (sinr[i - 1] <= OUTAGE_DB && sinr[i] <= OUTAGE_DB) legs.push([ll[i - 1], ll[i]]);
    if (legs.length) L.polyline(legs, { color: css(OUTAGE_RGB), weight: 3, dashArray: "4 4", interactive: false }).addTo(leaf.paths);
    state.drawn[p.planner] = ll.length;
  });
}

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
    state.tiles = info.tiles || null;
    state.start = state.goal = null;
    state.clickNext = "start";
    const bandSel = $("band-select");
    bandSel.innerHTML = "";
    for (const b of info.bands) {
      const o = document.createElement("option");
      o.value = o.textContent = b.id;
      bandSel.appendChild(o);
    }
    state.band = bandSel.value;
    clearResults();
    const slider = $("agl");
    slider.max = String(Math.floor(info.vertical.top_agl));
    if (Number(slider.value) > info.vertical.top_agl) slider.value = slider.max;
    $("agl-value").textContent = slider.value;
    try {
      state.sites = (await apiJson(`/v1/ui/maps/${mapId}/sites`)).sites;
    } catch (e) { state.sites = []; }
    const [x0, y0, x1, y1] = info.bounds.bbox;
    $("map-status").textContent = `${info.city}: x ${x0}..${x1}, y ${y0}..${y1} (EPSG:${info.bounds.crs_epsg}), ` +
      `${state.sites.length} sites (${info.antenna.kind}), top ${info.vertical.top_agl} m AGL`;
    if (!info.bounds.bbox_lonlat) {
      $("map-status").textContent += ". This map has a local grid without CRS: it cannot be shown on the map.";
      setBaseLayer(); setDataLayer(); leaf.sites.clearLayers(); drawMarks();
      return;
    }
    leaf.map.fitBounds(bboxLatLng(), { animate: false });
    setBaseLayer();
    setDataLayer();
    drawSites();
    drawMarks();
  });
}

function setPosition(which, lat, lon) {
  const r6 = (v) => Math.round(v * 1e6) / 1e6;
  $(`${which}-lon`).value = r6(lon); $(`${which}-lat`).value = r6(lat);
  state[which] = { lon: r6(lon), lat: r6(lat) };
}

function onMapClick(ev) {
  if (!state.map || !state.map.bounds.bbox_lonlat) return;
  const which = state.clickNext;
  setPosition(which, ev.latlng.lat, ev.latlng.lng);
  state.clickNext = which === "start" ? "goal" : "start";
  $("click-hint").textContent = which === "start" ? "Now click the goal." : "Click Plan (or click again for a new start).";
  drawMarks();
}

// Paths, table and profile belong to one band: cleared when the band (or the map) changes.
function clearResults() {
  state.paths = [];
  state.results = null;
  drawPaths();
  renderTable();
  drawProfile(null);
  $("plan-status").textContent = "";
}

// -- planning ---------------------------------------------------------------------------------------------
function position(which) {
  const num = (id) => { const v = $(id).value.trim(); return v === "" ? null : Number(v); };
  const p = { lon: num(`${which}-lon`), lat: num(`${which}-lat`) };
  const agl = num(`${which}-agl`);
  if (agl !== null) p.agl = agl;
  return p;
}

function pathRequest(planner) {
  const body = { map: state.map.map_id, band: state.band, planner, start: position("start"), goal: position("goal") };
  const zones = $("zones-select").value;
  if (zones && $("zones-use").checked) body.zones = [zones];
  const dep = departure();
  if (dep) body.mission = { departure: dep };
  return body;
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
  state.start = s.lon !== null && s.lat !== null ? s : null;
  state.goal = g.lon !== null && g.lat !== null ? g : null;
  drawMarks();
  state.lastRequest = pathRequest(planners[0]);
  const band = state.band;
  try {
    const results = await Promise.allSettled(planners.map(async (planner) => {
      const body = pathRequest(planner);
      const feature = await (await planOne(body)).json();
      return { planner, body, feature, metrics: feature.properties.metrics };
    }));
    if (band !== state.band) return; // the band changed while planning: these results are stale
    state.paths = results.filter((x) => x.status === "fulfilled").map((x) => x.value);
    state.results = { band, agl: position("start").agl };
    const failed = results.filter((x) => x.status === "rejected");
    if (failed.length) showError(failed[0].reason, "Planning");
    renderTable();
    drawPaths();
    if (state.paths.length) {
      await guarded("The profile", async () => drawProfile(await loadSection(state.paths[0].body)));
    } else drawProfile(null);
    $("plan-status").textContent = `${state.paths.length} of ${planners.length} planned (${band})`;
  } finally {
    $("plan").disabled = false;
    state.planning = false;
  }
}

const fmt = (v, d) => (v === null || v === undefined || Number.isNaN(v) ? "-" : Number(v).toFixed(d));

function renderTable() {
  const tb = document.querySelector("#metrics tbody");
  tb.innerHTML = "";
  $("metrics-caption").textContent = state.paths.length
    ? `Band ${state.results.band}: outage (%) is the share of the path nodes (about one per metre) with SINR <= ${OUTAGE_DB} dB`
    : "No paths yet.";
  for (const p of state.paths) {
    const m = p.metrics, tr = document.createElement("tr");
    tr.dataset.planner = p.planner;
    const outages = m.outage_lengths_m.length ? m.outage_lengths_m.map((v) => fmt(v, 1)).join(", ") : "none";
    const cells = [fmt(m.mean_sinr_db, 2), fmt(100 * m.outage_probability, 1), outages, fmt(m.length_m, 1),
      String(m.handovers)];
    const name = document.createElement("td");
    name.innerHTML = `<span class="swatch" style="background:${PLANNER_COLOURS[p.planner] || "#000"}"></span>`;
    name.appendChild(document.createTextNode(p.planner));
    tr.appendChild(name);
    cells.forEach((c, i) => {
      const td = document.createElement("td");
      td.textContent = c;
      td.dataset.metric = ["mean_sinr_db", "outage_percent", "outage_lengths_m", "length_m", "handovers"][i];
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

// -- the profile: the full-resolution vertical section along start -> goal (GET /v1/maps/{id}/profile) ----
async function loadSection(body) {
  const ll = (p) => `${p.lon},${p.lat}`;
  return apiJson(`/v1/maps/${body.map}/profile?band=${encodeURIComponent(body.band)}` +
    `&from=${ll(body.start)}&to=${ll(body.goal)}&lonlat=true`);
}

// Distance (m) along the section of lon/lat points: projected onto its line in local east/north degrees
// scaled by the section's own length, so no projection library is needed.
function alongSection(sec) {
  const n = sec.samples, c = Math.cos(sec.lat[0] * Math.PI / 180);
  const ax = sec.lon[0] * c, ay = sec.lat[0], bx = sec.lon[n - 1] * c, by = sec.lat[n - 1];
  const len = (n - 1) * sec.step_m, d2 = (bx - ax) ** 2 + (by - ay) ** 2 || 1;
  return (lon, lat) => ((lon * c - ax) * (bx - ax) + (lat - ay) * (by - ay)) / d2 * len;
}

function drawProfile(sec) {
  const cv = $("profile-canvas"), g = cv.getContext("2d");
  const W = cv.width, H = cv.height, L0 = 60, R = 20, T = 34, B = 40;
  g.clearRect(0, 0, W, H);
  state.profile = { drawn: {}, samples: 0 };
  $("profile-caption").textContent = "";
  if (!sec || !state.paths.length) return;
  const n = sec.samples, len = (n - 1) * sec.step_m, at = alongSection(sec);
  const lines = state.paths.map((p) => {
    const pr = p.feature.properties;
    return { planner: p.planner, dist: p.feature.geometry.coordinates.map(([lon, lat]) => at(lon, lat)),
      amsl: pr.amsl, sinr: pr.sinr_db };
  });
  let zlo = Math.min(...sec.ground), zhi = Math.max(...sec.surface);
  for (const l of lines) for (const z of l.amsl) zhi = Math.max(zhi, z);
  zlo = Math.floor(zlo - 2);
  zhi = Math.min(sec.z0 + sec.levels - 1, Math.ceil(zhi + 10));
  const pw = W - L0 - R, ph = H - T - B;
  const X = (d) => L0 + d / Math.max(len, 1) * pw, Y = (z) => T + (zhi - z) / (zhi - zlo) * ph;
  // every canvas pixel of the plot: the sample under it, then ground (brown), surface (dark) or SINR
  const img = g.createImageData(pw, ph);
  for (let i = 0; i < pw; i++) {
    const k = Math.min(n - 1, Math.max(0, Math.round((i + 0.5) / pw * (n - 1))));
    const col = sec.sinr_db[k], ground = sec.ground[k], surface = sec.surface[k];
    for (let j = 0; j < ph; j++) {
      const z = zhi - (j + 0.5) / ph * (zhi - zlo), o = 4 * (j * pw + i);
      let rgb;
      if (z < ground) rgb = [107, 90, 69];
      else if (z < surface) rgb = [43, 43, 43];
      else {
        const v = col[Math.round(z - sec.z0)];
        rgb = v === null || v === undefined ? [223, 231, 241] : sinrRgb(v);
      }
      img.data[o] = rgb[0]; img.data[o + 1] = rgb[1]; img.data[o + 2] = rgb[2]; img.data[o + 3] = 255;
    }
  }
  g.putImageData(img, L0, T);
  // the guard floor and the ceiling, dashed
  const trace = (d, z) => { g.beginPath(); d.forEach((dd, i) => (i ? g.lineTo(X(dd), Y(z[i])) : g.moveTo(X(dd), Y(z[i])))); g.stroke(); };
  const sd = sec.ground.map((_, k) => k * sec.step_m);
  g.setLineDash([5, 4]); g.strokeStyle = "rgba(255,255,255,0.8)"; g.lineWidth = 1;
  trace(sd, sec.floor); trace(sd, sec.ceiling.map((z) => Math.min(z, zhi)));
  g.setLineDash([]);
  // paths: planner colour on a white halo, nodes in outage ringed red
  for (const l of lines) {
    g.strokeStyle = "rgba(255,255,255,0.9)"; g.lineWidth = 5; trace(l.dist, l.amsl);
    g.strokeStyle = PLANNER_COLOURS[l.planner] || "#000"; g.lineWidth = 2.5; trace(l.dist, l.amsl);
    g.strokeStyle = css(OUTAGE_RGB); g.lineWidth = 1;
    l.dist.forEach((dd, i) => {
      if (l.sinr[i] <= OUTAGE_DB) { g.beginPath(); g.arc(X(dd), Y(l.amsl[i]), 3, 0, 2 * Math.PI); g.stroke(); }
    });
    state.profile.drawn[l.planner] = l.dist.length;
  }
  // axes and legend
  g.strokeStyle = "#333"; g.lineWidth = 1; g.strokeRect(L0, T, pw, ph);
  g.fillStyle = "#333"; g.font = "11px sans-serif";
  for (let k = 0; k <= 5; k++) {
    const z = zlo + k * (zhi - zlo) / 5, dd = k * len / 5;
    g.fillText(z.toFixed(0), L0 - 30, Y(z) + 4);
    g.fillText(dd.toFixed(0), X(dd) - 8, H - B + 14);
  }
  g.save(); g.translate(14, T + ph / 2 + 50); g.rotate(-Math.PI / 2);
  g.fillText("altitude AMSL (m)", 0, 0); g.restore();
  g.fillText("distance along start -> goal (m)", W / 2 - 80, H - 8);
  let lx = L0;
  for (const l of lines) {
    g.fillStyle = PLANNER_COLOURS[l.planner] || "#000"; g.fillRect(lx, 10, 14, 4);
    g.fillStyle = "#111"; g.fillText(l.planner, lx + 18, 16); lx += 90;
  }
  const [lo, hi] = sinrRange();
  for (let k = 0; k <= 40; k++) { g.fillStyle = css(viridis(k / 40)); g.fillRect(W - R - 210 + 5 * k, 6, 5, 8); }
  g.fillStyle = "#111";
  g.fillText(`SINR ${lo} dB`, W - R - 280, 14);
  g.fillText(`${hi} dB`, W - R - 4 - 30, 26);
  g.fillText("dark: buildings, brown: ground, dashed: limits", W - R - 300, 26);
  const top = sec.surface.reduce((b, v, k) => (v > sec.surface[b] ? k : b), 0);
  state.profile = Object.assign(state.profile, { samples: n, band: sec.band, surfaceMax: sec.surface[top],
    surfaceMaxAt: top * sec.step_m, frame: { left: L0, top: T, width: pw, height: ph, length: len, zlo, zhi } });
  $("profile-caption").textContent = `(band ${sec.band}, ${n} samples, ${sec.step_m.toFixed(2)} m apart)`;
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
    state.formats = fm.formats.filter((f) => f.name !== "intent"); // an intent needs a departure time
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

// -- airspace: geozones (POST/GET /v1/zones) and checks of missions planned elsewhere (/v1/routes/*) -----------
const RESTRICTION_COLOURS = { PROHIBITED: "#d7191c", REQ_AUTHORISATION: "#fd8d3c", CONDITIONAL: "#e6c229",
  NO_RESTRICTION: "#2b83ba" };
const VIOLATION_COLOUR = "#e7298a";

function departure() {
  const v = $("departure").value;
  return v ? new Date(v + "Z").toISOString() : null;
}

// Whether a zone (its GeoJSON properties) is active at `when` (a Date; null: every zone counts).
function zoneActive(props, when) {
  if (!props.windows || !props.windows.length || !when) return true;
  const day = ["SUN", "MON", "TUE", "WED", "THU", "FRI", "SAT"][when.getUTCDay()];
  const hm = when.toISOString().slice(11, 19);
  return props.windows.some((w) => {
    if (w.start && when < new Date(w.start)) return false;
    if (w.end && when > new Date(w.end)) return false;
    if (w.days && !w.days.includes(day)) return false;
    if (w.daily_start && w.daily_end) {
      return w.daily_end > w.daily_start ? hm >= w.daily_start && hm <= w.daily_end
        : hm >= w.daily_start || hm <= w.daily_end;
    }
    return true;
  });
}

async function loadZoneSets(select) {
  await guarded("Listing zone sets", async () => {
    const doc = await apiJson("/v1/zones");
    const sel = $("zones-select"), keep = select || sel.value;
    sel.innerHTML = '<option value="">none</option>';
    for (const z of doc.zone_sets) {
      const o = document.createElement("option");
      o.value = z.id; o.textContent = `${z.name} (${z.zones} zones, ${z.source})`;
      sel.appendChild(o);
    }
    sel.value = doc.zone_sets.some((z) => z.id === keep) ? keep : "";
    await drawZones();
  });
}

async function drawZones() {
  leaf.zones.clearLayers();
  state.zones = { drawn: 0, active: 0 };
  const id = $("zones-select").value;
  const box = $("zones-legend");
  box.innerHTML = "";
  if (!id) return;
  const doc = await apiJson(`/v1/zones/${id}`);
  const dep = departure(), when = dep ? new Date(dep) : null;
  L.geoJSON(doc.geojson, {
    style: (f) => {
      const on = zoneActive(f.properties, when);
      if (on) state.zones.active++;
      return { color: RESTRICTION_COLOURS[f.properties.restriction] || "#444", weight: 2,
        fillOpacity: on ? 0.3 : 0.05, dashArray: f.properties.windows.length ? "6 4" : null };
    },
    onEachFeature: (f, layer) => {
      const p = f.properties, lim = `${p.lower_m}-${p.upper_m} m (${p.lower_ref}/${p.upper_ref})`;
      const when2 = p.windows.length ? `; time-limited${zoneActive(p, when) ? ", active" : ", not active"}` : "";
      layer.bindTooltip(`${p.id}${p.name ? " (" + p.name + ")" : ""}: ${p.restriction}, ${lim}${when2}`);
      state.zones.drawn++;
    },
  }).addTo(leaf.zones);
  for (const [k, c] of Object.entries(RESTRICTION_COLOURS)) {
    const sw = document.createElement("span");
    sw.className = "swatch"; sw.style.background = c;
    box.appendChild(sw);
    const t = document.createElement("span"); t.textContent = k.toLowerCase().replace("_", " "); box.appendChild(t);
  }
  const t = document.createElement("span");
  t.textContent = `; dashed: time-limited (faint when not active${when ? " at the departure" : ""})`;
  box.appendChild(t);
}

async function uploadZones(ev) {
  ev.preventDefault();
  clearError();
  const f = $("zones-file").files[0];
  if (!f) { showError(new Error("choose a zone file first"), "Uploading zones"); return; }
  await guarded("Uploading zones", async () => {
    const doc = await apiJson(`/v1/zones?name=${encodeURIComponent(f.name)}`, { method: "POST", body: await f.text(),
      headers: { "Content-Type": "application/json" } });
    $("check-status").textContent = `zone set ${doc.id}: ${doc.zones} zones (${doc.source})`;
    await loadZoneSets(doc.id);
  });
}

function missionForm() {
  const f = $("mission-file").files[0];
  if (!f) throw new Error("choose a mission file first (.plan, .waypoints, .kmz, .kml, .gpx, .geojson)");
  if (!state.map) throw new Error("select or build a map first");
  const form = new FormData();
  form.append("file", f, f.name);
  form.append("map", state.map.map_id);
  form.append("band", state.band);
  const zones = $("zones-select").value;
  if (zones) form.append("zones", zones);
  const dep = departure();
  if (dep) form.append("departure", dep);
  return form;
}

function drawCheck(doc) {
  leaf.check.clearLayers();
  L.geoJSON(doc.track, {
    style: (f) => ({ mission: { color: "#111", weight: 3 }, outage: { color: css(OUTAGE_RGB), weight: 5 } }[f.properties.kind]
      || { color: VIOLATION_COLOUR, weight: 6, dashArray: "2 6" }),
    onEachFeature: (f, layer) => layer.bindTooltip(f.properties.kind === "geozone"
      ? `geozone ${f.properties.zone} (${f.properties.restriction})` : f.properties.kind),
  }).addTo(leaf.check);
  const m = doc.metrics, tb = document.querySelector("#violations tbody");
  tb.innerHTML = "";
  for (const v of doc.violations) {
    const tr = document.createElement("tr");
    for (const c of [v.kind, v.zone || "", fmt(v.from.distance_m, 0), fmt(v.to.distance_m, 0), fmt(v.length_m, 0)]) {
      const td = document.createElement("td"); td.textContent = c; tr.appendChild(td);
    }
    tb.appendChild(tr);
  }
  document.querySelector("#violations caption").textContent = doc.violations.length
    ? `${doc.violations.length} violation span(s)` : "No violation.";
  state.check = { violations: doc.violations.length, outageSpans: m.outage_spans.length, points: doc.points };
  return `${doc.format} mission, ${doc.points} points, ${fmt(m.length_m, 0)} m: mean SINR ${fmt(m.mean_sinr_db, 2)} dB, ` +
    `outage ${fmt(100 * m.outage_probability, 1)} % in ${m.outage_spans.length} span(s), ${doc.violations.length} violation span(s)`;
}

async function checkMission(ev) {
  if (ev) ev.preventDefault();
  clearError();
  await guarded("Checking the mission", async () => {
    const doc = await apiJson("/v1/routes/check", { method: "POST", body: missionForm() });
    $("check-status").textContent = drawCheck(doc);
  });
}

async function repairMission() {
  clearError();
  await guarded("Repairing the mission", async () => {
    const form = missionForm();
    form.append("planner", "caa3d");
    $("check-status").textContent = "repairing...";
    const doc = await apiJson("/v1/routes/repair", { method: "POST", body: form });
    const text = drawCheck(doc.check);
    const bytes = Uint8Array.from(atob(doc.mission.base64), (c) => c.charCodeAt(0));
    const a = document.createElement("a");
    a.href = URL.createObjectURL(new Blob([bytes], { type: doc.mission.media_type }));
    a.download = doc.mission.filename;
    document.body.appendChild(a); a.click(); a.remove();
    state.lastDownload = doc.mission.filename;
    $("check-status").textContent = `repaired (${fmt(100 * doc.changed_share, 1)} % of the track re-planned, ` +
      `${doc.mission.filename}): ${text}`;
  });
}

// -- fleets: POST /v1/fleets, then the paths with a time slider (who is where when) ---------------------------
async function planFleet(ev) {
  ev.preventDefault();
  clearError();
  const f = $("fleet-file").files[0];
  if (!f) { showError(new Error("choose a fleet file first (JSON: band, missions, ...)"), "Planning the fleet"); return; }
  if (!state.map) { showError(new Error("select or build a map first"), "Planning the fleet"); return; }
  await guarded("Planning the fleet", async () => {
    let body;
    try { body = JSON.parse(await f.text()); } catch (e) { throw new Error(`${f.name} is not JSON: ${e.message}`); }
    body.map = state.map.map_id;
    body.band = body.band || state.band;
    const zones = $("zones-select").value;
    if (zones) body.zones = [...new Set([...(body.zones || []), zones])];
    const r = await api("/v1/fleets", { method: "POST", json: body });
    const loc = r.headers.get("Location");
    for (;;) {
      const job = await apiJson(loc);
      $("fleet-status").textContent = `${job.status} ${job.progress} %`;
      if (job.status === "successful") break;
      if (job.status === "failed" || job.status === "dismissed") {
        throw new ApiError(422, job.error || { title: `The fleet ${job.status}`, detail: job.message });
      }
      await new Promise((ok) => setTimeout(ok, 400));
    }
    const doc = await apiJson(`${loc}/results`);
    drawFleet(doc);
  });
}

function drawFleet(doc) {
  leaf.fleet.clearLayers();
  const feats = doc.geojson.features;
  const colour = (k) => ["#1b9e77", "#d95f02", "#7570b3", "#e7298a", "#66a61e", "#e6ab02", "#a6761d"][k % 7];
  const flights = feats.map((f, k) => {
    const ll = f.geometry.coordinates.map(([lon, lat]) => [lat, lon]);
    L.polyline(ll, { color: colour(k), weight: 2, opacity: 0.6 }).bindTooltip(`${f.properties.id} (${f.properties.how}), ` +
      `${f.properties.departure.slice(11, 19)}-${f.properties.arrival.slice(11, 19)} UTC`).addTo(leaf.fleet);
    return { id: f.properties.id, ll, t: f.properties.times.map((x) => Date.parse(x)), colour: colour(k) };
  });
  const t0 = Math.min(...flights.map((f) => f.t[0])), t1 = Math.max(...flights.map((f) => f.t[f.t.length - 1]));
  state.fleet = { flights, t0, t1, summary: doc.summary, airborne: 0 };
  const slider = $("fleet-time");
  slider.min = "0"; slider.max = String(Math.round((t1 - t0) / 1000)); slider.value = "0"; slider.disabled = false;
  const sm = doc.summary;
  $("fleet-status").textContent = `${sm.planned} of ${sm.missions} missions planned (alone ${sm.how.alone}, delayed ` +
    `${sm.how.delayed}, layer ${sm.how.layer}, re-routed ${sm.how.rerouted}), ${sm.conflicts} conflicts`;
  fleetAt(0);
}

// Every flight airborne at `sec` seconds after the first departure, as a dot where it is then.
function fleetAt(sec) {
  leaf.fleetNow.clearLayers();
  const F = state.fleet;
  if (!F) return;
  const now = F.t0 + 1000 * sec;
  let airborne = 0;
  for (const f of F.flights) {
    if (now < f.t[0] || now > f.t[f.t.length - 1]) continue;
    let i = 1;
    while (i < f.t.length - 1 && f.t[i] < now) i++;
    const a = (now - f.t[i - 1]) / Math.max(f.t[i] - f.t[i - 1], 1);
    const p = [f.ll[i - 1][0] + a * (f.ll[i][0] - f.ll[i - 1][0]), f.ll[i - 1][1] + a * (f.ll[i][1] - f.ll[i - 1][1])];
    L.circleMarker(p, { radius: 6, color: "#000", weight: 1, fillColor: f.colour, fillOpacity: 1 })
      .bindTooltip(f.id).addTo(leaf.fleetNow);
    airborne++;
  }
  F.airborne = airborne;
  $("fleet-clock").textContent = `${new Date(now).toISOString().slice(11, 19)} UTC: ${airborne} airborne`;
}

// -- wiring ---------------------------------------------------------------------------------------------
function init() {
  initMap();
  $("api-key").value = apiKey();
  $("save-key").addEventListener("click", async () => {
    localStorage.setItem("covpath.apiKey", $("api-key").value.trim());
    clearError();
    await loadCatalog(); await loadCities(); await loadMaps(); await loadZoneSets();
  });
  $("error-close").addEventListener("click", clearError);
  $("refresh-maps").addEventListener("click", () => loadMaps());
  $("map-select").addEventListener("change", (e) => selectMap(e.target.value));
  $("band-select").addEventListener("change", (e) => { state.band = e.target.value; clearResults(); setDataLayer(); });
  $("layer-select").addEventListener("change", setDataLayer);
  $("agl").addEventListener("input", () => { $("agl-value").textContent = $("agl").value; });
  $("agl").addEventListener("change", setDataLayer);
  $("opacity").addEventListener("input", () => { if (leaf.data) leaf.data.setOpacity(Number($("opacity").value) / 100); });
  for (const which of ["start", "goal"]) {
    for (const k of ["lon", "lat"]) {
      $(`${which}-${k}`).addEventListener("change", () => {
        const p = position(which);
        state[which] = p.lon !== null && p.lat !== null ? { lon: p.lon, lat: p.lat } : null;
        drawMarks();
      });
    }
  }
  $("plan").addEventListener("click", plan);
  $("city-form").addEventListener("submit", uploadCity);
  $("build").addEventListener("click", buildMap);
  $("zones-form").addEventListener("submit", uploadZones);
  $("zones-select").addEventListener("change", () => guarded("Drawing zones", drawZones));
  $("departure").addEventListener("change", () => guarded("Drawing zones", drawZones));
  $("check-form").addEventListener("submit", checkMission);
  $("repair-mission").addEventListener("click", repairMission);
  $("fleet-form").addEventListener("submit", planFleet);
  $("fleet-time").addEventListener("input", () => fleetAt(Number($("fleet-time").value)));
  Promise.all([loadCatalog(), loadCities(), loadMaps(), loadZoneSets()]).then(() => { state.ready = true; });
}

document.addEventListener("DOMContentLoaded", init);
