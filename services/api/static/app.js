// covpath web page: the coverage map (Leaflet, tiles from the API), path planning, the full-resolution
// profile, downloads and map builds, over the public API. Plain JavaScript, no build step; the libraries
// are vendored under /static/vendor and nothing is loaded from another host. State the tests read is kept
// in window.covpathState.
"use strict";

const PLANNER_COLOURS = {
  straight: "#d62728", agl22: "#ff7f0e", och: "#9467bd", caastar: "#2ca02c", caastar_safe: "#8c564b",
  caa3d: "#1f77b4",
};
// straight, agl22 and och fly one ground track: besides colour and width, a dash pattern tells them apart
const PLANNER_DASHES = { straight: null, agl22: "12 8", och: "2 7", caastar: null, caastar_safe: "14 5 3 5", caa3d: null };
const SPARE_COLOURS = ["#e377c2", "#17becf", "#bcbd22", "#7f7f7f"]; // planners registered later
const SPARE_DASHES = ["9 5", "3 5", "14 4 2 4", null];
const DEFAULT_TICKED = ["straight", "agl22", "caastar"]; // the planners ticked when the page opens
const OUTAGE_DB = -6;
const OUTAGE_RGB = [220, 20, 20]; // the outage layer's red (covpath.tiles)
const SECTOR_SPOKE_M = 60; // length of a sector's direction mark on the map
const READOUT_PAUSE_MS = 350; // the pointer rests this long before the point under it is asked for
const SPREAD_QUANTILES = [0.02, 0.98]; // the spread colour scale runs over these quantiles of the values in view
const MIN_SPREAD_DB = 6; // ... and spans at least this much
const SITE_LABELS_MAX = 60; // up to this many sites carry their id on the map; more: on hover
const PROFILE_MIN_W = 560; // the profile never shrinks below this (CSS px): it scrolls in its box instead
const SHORT_FORMAT = { geojson: "GeoJSON", plan: "QGroundControl", waypoints: "ArduPilot", wpml: "DJI WPML",
  kml: "KML", gpx: "GPX", csv: "CSV", intent: "F3548 intent" };

const state = {
  maps: [], map: null, sites: [], tiles: null, band: null,
  start: null, goal: null, clickNext: "start",
  paths: [], drawn: {}, profile: { drawn: {}, samples: 0 }, section: null, highlight: null,
  colour: { mode: "spread", range: null, key: null }, readout: null, refused: null,
  lastRequest: null, lastError: null, job: null, busy: 0, formats: [], tilesLoaded: 0,
};
window.covpathState = state;
const leaf = { map: null, base: null, data: null, sites: null, paths: null, marks: null, zones: null, check: null,
  fleet: null, fleetNow: null, area: null, lines: {} };
window.covpathLeaflet = leaf;

const $ = (id) => document.getElementById(id);
const el = (tag, props = {}, ...kids) => {
  const e = Object.assign(document.createElement(tag), props);
  for (const k of kids) e.append(k);
  return e;
};

// -- API access ---------------------------------------------------------------------------------------------
function apiKey() { return localStorage.getItem("covpath.apiKey") || ""; }

class ApiError extends Error {
  constructor(status, problem) {
    super(problem.title || `HTTP ${status}`);
    this.status = status;
    this.problem = problem;
  }
}

// A mistake found by the page itself (an input it cannot read), in the page's own words.
class PageError extends Error {
  constructor(message, fields = [], title = "Check the input") {
    super(message);
    this.fields = fields;
    this.title = title;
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

// -- errors: one message box, placed next to what caused it and scrolled into view --------------------------
// The server names fields by their place in the request (start.lon, mission.departure); the page says
// which of its own inputs that is.
const FIELD_LABELS = {
  "start": "Start (lon, lat)", "start.lon": "Start lon", "start.lat": "Start lat", "start.x": "Start (lon, lat)",
  "start.y": "Start (lon, lat)", "start.agl": "Start AGL", "start.z": "Start AGL",
  "goal": "Goal (lon, lat)", "goal.lon": "Goal lon", "goal.lat": "Goal lat", "goal.x": "Goal (lon, lat)",
  "goal.y": "Goal (lon, lat)", "goal.agl": "Goal AGL", "goal.z": "Goal AGL",
  "map": "Map", "band": "Band", "planner": "Planners", "params": "Planners", "zones": "Zone set",
  "mission": "Departure (UTC)", "mission.departure": "Departure (UTC)", "departure": "Departure (UTC)",
  "agl": "Height", "position": "The point", "layer": "Layer", "z": "Zoom",
  "city": "City", "bands": "Bands", "antenna": "Antenna", "name": "Name", "crs_epsg": "CRS (EPSG, footprints)",
  "dsm": "DSM", "dtm": "DTM", "footprints": "Footprints", "sites": "Sites", "file": "The chosen file",
  "X-API-Key": "API key",
};
const FIELD_INPUTS = {
  "start": ["start-lon", "start-lat"], "start.lon": ["start-lon"], "start.lat": ["start-lat"],
  "start.x": ["start-lon", "start-lat"], "start.y": ["start-lon", "start-lat"], "start.agl": ["start-agl"],
  "start.z": ["start-agl"], "goal": ["goal-lon", "goal-lat"], "goal.lon": ["goal-lon"], "goal.lat": ["goal-lat"],
  "goal.x": ["goal-lon", "goal-lat"], "goal.y": ["goal-lon", "goal-lat"], "goal.agl": ["goal-agl"],
  "goal.z": ["goal-agl"], "band": ["band-select"], "map": ["map-select"], "zones": ["zones-select"],
  "mission": ["departure"], "mission.departure": ["departure"], "planner": ["planners"], "agl": ["agl"],
  "bands": ["build-bands"], "city": ["city-select"], "X-API-Key": ["api-key"],
};

// The page's label of a server field ("start.lon" -> "Start lon"); fields of an uploaded file keep their name.
function fieldLabel(field, context) {
  if (!field) return null;
  const f = String(field).replace(/^body\./, "");
  if (context === "file") return `the file's ${f}`;
  for (let k = f; k; k = k.includes(".") ? k.slice(0, k.lastIndexOf(".")) : "") {
    if (FIELD_LABELS[k]) return FIELD_LABELS[k];
  }
  return f;
}

function inputsOf(field) {
  if (!field) return [];
  const f = String(field).replace(/^body\./, "");
  for (let k = f; k; k = k.includes(".") ? k.slice(0, k.lastIndexOf(".")) : "") if (FIELD_INPUTS[k]) return FIELD_INPUTS[k];
  return [];
}

// server vocabulary inside a reason ("give mission.departure") in the page's words
const inPageTerms = (text) => String(text || "").replace(/\b(start|goal)\.(lon|lat|agl|x|y|z)\b|\bmission\.departure\b/g,
  (m) => FIELD_LABELS[m] || m);

function bboxText() {
  const b = state.map && state.map.bounds.bbox_lonlat;
  if (!b) return "";
  return `lon ${b[0].toFixed(5)} to ${b[2].toFixed(5)}, lat ${b[1].toFixed(5)} to ${b[3].toFixed(5)}`;
}

function explainField(code, field, reason, context) {
  const label = fieldLabel(field, context);
  const which = field && String(field).split(".")[0];
  if (code === "outside-area" && (which === "start" || which === "goal") && context !== "file") {
    const lon = $(`${which}-lon`).value, lat = $(`${which}-lat`).value, name = which === "start" ? "Start" : "Goal";
    return `${name} (lon ${lon}, lat ${lat}) is outside the map's area (${bboxText()}): click inside the dashed outline`;
  }
  if (code === "outside-area") return `${label ? label + " " : ""}is outside the map's area (${bboxText()})`;
  return label ? `${label}: ${inPageTerms(reason)}` : inPageTerms(reason);
}

// {title, detail, fields} of an error in the page's terms
function describe(err, context) {
  if (err instanceof PageError) return { title: err.title, detail: err.message, fields: err.fields };
  if (!(err instanceof ApiError)) return { title: "Error", detail: String(err && err.message ? err.message : err), fields: [] };
  const p = err.problem || {};
  let detail, fields = [];
  if (Array.isArray(p.detail)) { // FastAPI's own validation answer
    const list = p.detail.map((d) => ({ field: (d.loc || []).filter((x) => x !== "body").join("."), reason: d.msg }));
    detail = list.map((d) => explainField(null, d.field, d.reason, context)).join("; ");
    fields = list.map((d) => d.field);
  } else if (Array.isArray(p.errors) && p.errors.length) {
    detail = p.errors.map((d) => explainField(p.code, d.field, d.reason, context)).join("; ");
    fields = p.errors.map((d) => d.field);
  } else if (p.field) {
    detail = explainField(p.code, p.field, p.reason || p.detail, context);
    fields = [p.field];
  } else detail = inPageTerms(p.reason || p.detail || "");
  if (err.status === 401 || err.status === 403) {
    detail = `${detail}${!detail || /[.!?]$/.test(detail) ? "" : "."} Enter a valid API key at the top of the page.`.trim();
  }
  return { title: p.title || `HTTP ${err.status}`, detail, fields };
}

function markInvalid(ids, on) {
  for (const id of ids) {
    const e = $(id);
    if (!e) continue;
    e.classList.toggle("invalid", on);
    if (on) e.setAttribute("aria-invalid", "true"); else e.removeAttribute("aria-invalid");
  }
}

// Show `err` right after `anchor` (the control or form it came from; the header for a key problem) and
// scroll it into view if it is not.
function showError(err, context, anchor, opts = {}) {
  const { title, detail, fields } = describe(err, opts.fields);
  const box = $("error");
  const keyProblem = err instanceof ApiError && (err.status === 401 || err.status === 403);
  const where = keyProblem || !anchor ? document.querySelector("header") : anchor;
  if (box.previousElementSibling !== where) where.insertAdjacentElement("afterend", box);
  box.classList.toggle("page-level", where.tagName === "HEADER");
  $("error-title").textContent = (context ? context + ": " : "") + (title || "Error");
  $("error-detail").textContent = detail;
  markInvalid([...document.querySelectorAll(".invalid")].map((e) => e.id), false);
  const ids = fields.flatMap((f) => inputsOf(f));
  markInvalid(ids, true);
  box.hidden = false;
  state.lastError = { status: err.status || null, title, detail, field: fields[0] || null, fields,
    code: (err.problem && err.problem.code) || null, anchor: where.id || where.tagName.toLowerCase() };
  revealError();
}

function revealError() {
  const box = $("error");
  if (box.hidden) return;
  const r = box.getBoundingClientRect();
  if (r.top < 0 || r.bottom > window.innerHeight) box.scrollIntoView({ block: "center", behavior: "instant" });
}

function clearError() {
  $("error").hidden = true;
  state.lastError = null;
  markInvalid([...document.querySelectorAll(".invalid")].map((e) => e.id), false);
}

async function guarded(context, fn, anchor, opts) {
  state.busy++;
  try { return await fn(); } catch (e) { showError(e, context, anchor, opts); return undefined; } finally { state.busy--; }
}

// -- what people type: coordinates and heights ---------------------------------------------------------------
// Decimal degrees with a point or a comma ("3.72", "3,72", "-3,72"), or degrees, minutes and seconds with
// the usual marks and a hemisphere letter ("51°04'N", "3° 43' 12\" E", "N 51 4 30"). Returns {value}
// (null when empty) or {error}, in the page's words.
function parseAngle(raw, kind) {
  const what = kind === "lat" ? "latitude" : "longitude", max = kind === "lat" ? 90 : 180;
  const hemis = kind === "lat" ? "NS" : "EW";
  const example = kind === "lat" ? "51.0752, 51,0752 or 51° 04′ 31″ N" : "3.7145, 3,7145 or 3° 42′ 52″ E";
  const bad = (why) => ({ error: `"${raw.trim()}" is not a ${what}: ${why}. Type e.g. ${example}` });
  let s = String(raw).trim();
  if (s === "") return { value: null };
  s = s.replace(/[″”“]|''|′′/g, '"').replace(/[′’‘´`]/g, "'").replace(/[º˚]/g, "°").replace(/\s+/g, " ").replace(/[−–]/g, "-");
  const notNumber = "it is not a number, nor degrees, minutes and seconds";
  // one hemisphere letter, first or last
  let hemi = null, m = s.match(/^([A-Za-z])(?![A-Za-z])\s*(.*)$/) || s.match(/^(.*?)\s*(?<![A-Za-z])([A-Za-z])$/);
  if (m) {
    const first = /^[A-Za-z]/.test(s);
    hemi = (first ? m[1] : m[2]).toUpperCase(); s = first ? m[2] : m[1];
  }
  if (/[A-Za-z]/.test(s)) return bad(notNumber);
  if (hemi && !hemis.includes(hemi)) {
    const other = kind === "lat" ? "longitude" : "latitude";
    return bad(`a ${what} is ${hemis[0]} or ${hemis[1]}, not ${hemi}` + ("NSEW".includes(hemi) ? ` (is it the ${other}?)` : ""));
  }
  let sign = 1;
  if (s.startsWith("-")) { sign = -1; s = s.slice(1).trim(); } else if (s.startsWith("+")) s = s.slice(1).trim();
  if (sign < 0 && hemi) return bad("give a minus sign or a hemisphere letter, not both");
  const num = "(\\d+(?:[.,]\\d+)?|[.,]\\d+)";
  m = s.match(new RegExp(`^${num}(?:\\s*°\\s*|\\s+|$)(?:${num}(?:\\s*'\\s*|\\s+|$))?(?:${num}\\s*"?)?$`));
  if (!m || (!m[2] && m[3])) return bad(notNumber);
  const parts = [m[1], m[2], m[3]].filter((x) => x !== undefined).map((x) => Number(x.replace(",", ".")));
  const texts = [m[1], m[2], m[3]].filter((x) => x !== undefined);
  if (texts.slice(0, -1).some((x) => /[.,]/.test(x))) return bad("only its last part may have decimals");
  if (parts[1] !== undefined && parts[1] >= 60) return bad("minutes go up to 59");
  if (parts[2] !== undefined && parts[2] >= 60) return bad("seconds go up to 59");
  let v = parts[0] + (parts[1] || 0) / 60 + (parts[2] || 0) / 3600;
  if (hemi === "S" || hemi === "W") sign = -1;
  v *= sign;
  if (!Number.isFinite(v) || Math.abs(v) > max) return bad(`a ${what} lies between -${max} and ${max}`);
  return { value: Math.round(v * 1e7) / 1e7 };
}

// Metres above ground: "30", "30,5", "30 m". Returns {value} (null when empty) or {error}.
function parseHeight(raw) {
  const s = String(raw).trim().replace(/\s*m$/i, "").replace(",", ".");
  if (s === "") return { value: null };
  const v = /^[+]?(\d+(\.\d*)?|\.\d+)$/.test(s) ? Number(s) : NaN;
  if (/^-\s*(\d+(\.\d*)?|\.\d+)$/.test(s)) return { error: `"${String(raw).trim()}" is below the ground: heights above ground are 0 m or more` };
  if (!Number.isFinite(v)) return { error: `"${String(raw).trim()}" is not a height: type metres above ground, e.g. 30 or 30,5` };
  return { value: v };
}

const r6 = (v) => Math.round(v * 1e6) / 1e6;

// The start or goal the inputs hold: {point: {lon, lat, agl?} | null, errors: [{field, message}]}.
function readPoint(which) {
  const name = which === "start" ? "Start" : "Goal", errors = [];
  const lon = parseAngle($(`${which}-lon`).value, "lon"), lat = parseAngle($(`${which}-lat`).value, "lat");
  const agl = parseHeight($(`${which}-agl`).value);
  if (lon.error) errors.push({ field: `${which}.lon`, message: `${name} lon: ${lon.error}` });
  if (lat.error) errors.push({ field: `${which}.lat`, message: `${name} lat: ${lat.error}` });
  if (agl.error) errors.push({ field: `${which}.agl`, message: `${name} AGL: ${agl.error}` });
  if (errors.length) return { point: null, errors };
  if (lon.value === null || lat.value === null) {
    const missing = lon.value === null && lat.value === null ? "" : lon.value === null ? ".lon" : ".lat";
    return { point: null, errors: [{ field: which + missing,
      message: `${name}: click the map to set it, or type its lon and lat` }] };
  }
  const p = { lon: lon.value, lat: lat.value };
  if (agl.value !== null) p.agl = agl.value;
  return { point: p, errors };
}

function pointError(errors) {
  return new PageError(errors.map((e) => e.message).join("; "), errors.map((e) => e.field));
}

// -- colours: the tiles' own look-up tables (covpath.tiles: matplotlib viridis, 256 steps; tab20) ----------
const VIRIDIS_HEX =
  "44015444025645045745055946075a46085c460a5d460b5e470d60470e61471063471164471365481467481668481769" +
  "48186a481a6c481b6d481c6e481d6f481f70482071482173482374482475482576482677482878482979472a7a472c7a" +
  "472d7b472e7c472f7d46307e46327e46337f463480453581453781453882443983443a83443b84433d84433e85423f85" +
  "4240864241864142874144874045884046883f47883f48893e49893e4a893e4c8a3d4d8a3d4e8a3c4f8a3c508b3b518b" +
  "3b528b3a538b3a548c39558c39568c38588c38598c375a8c375b8d365c8d365d8d355e8d355f8d34608d34618d33628d" +
  "33638d32648e32658e31668e31678e31688e30698e306a8e2f6b8e2f6c8e2e6d8e2e6e8e2e6f8e2d708e2d718e2c718e" +
  "2c728e2c738e2b748e2b758e2a768e2a778e2a788e29798e297a8e297b8e287c8e287d8e277e8e277f8e27808e26818e" +
  "26828e26828e25838e25848e25858e24868e24878e23888e23898e238a8d228b8d228c8d228d8d218e8d218f8d21908d" +
  "21918c20928c20928c20938c1f948c1f958b1f968b1f978b1f988b1f998a1f9a8a1e9b8a1e9c891e9d891f9e891f9f88" +
  "1fa0881fa1881fa1871fa28720a38620a48621a58521a68522a78522a88423a98324aa8325ab8225ac8226ad8127ad81" +
  "28ae8029af7f2ab07f2cb17e2db27d2eb37c2fb47c31b57b32b67a34b67935b77937b87838b9773aba763bbb753dbc74" +
  "3fbc7340bd7242be7144bf7046c06f48c16e4ac16d4cc26c4ec36b50c46a52c56954c56856c66758c7655ac8645cc863" +
  "5ec96260ca6063cb5f65cb5e67cc5c69cd5b6ccd5a6ece5870cf5773d05675d05477d1537ad1517cd2507fd34e81d34d" +
  "84d44b86d54989d5488bd6468ed64590d74393d74195d84098d83e9bd93c9dd93ba0da39a2da37a5db36a8db34aadc32" +
  "addc30b0dd2fb2dd2db5de2bb8de29bade28bddf26c0df25c2df23c5e021c8e020cae11fcde11dd0e11cd2e21bd5e21a" +
  "d8e219dae319dde318dfe318e2e418e5e419e7e419eae51aece51befe51cf1e51df4e61ef6e620f8e621fbe723fde725";
const VIRIDIS = Array.from({ length: 256 }, (_, i) => [0, 2, 4].map((k) => parseInt(VIRIDIS_HEX.substr(6 * i + k, 2), 16)));
const VIRIDIS_INDEX = new Map();
VIRIDIS.forEach((c, i) => { const k = (c[0] << 16) | (c[1] << 8) | c[2]; if (!VIRIDIS_INDEX.has(k)) VIRIDIS_INDEX.set(k, i); });
const TAB20 = ["#1f77b4", "#aec7e8", "#ff7f0e", "#ffbb78", "#2ca02c", "#98df8a", "#d62728", "#ff9896", "#9467bd", "#c5b0d5", "#8c564b", "#c49c94", "#e377c2", "#f7b6d2", "#7f7f7f", "#c7c7c7", "#bcbd22", "#dbdb8d", "#17becf", "#9edae5"];
const clamp01 = (t) => Math.max(0, Math.min(1, t));
const viridis = (t) => VIRIDIS[Math.round(clamp01(t) * 255)];
// the range the server paints SINR tiles over, and the range the page shows (the same, or a spread one)
const serverRange = () => (state.tiles && state.tiles.sinr_range_db) || [-10, 30];
const sinrRange = () => state.colour.range || serverRange();
const sinrRgb = (db) => { const [lo, hi] = sinrRange(); return viridis((db - lo) / (hi - lo)); };
const css = (rgb) => `rgb(${rgb[0]},${rgb[1]},${rgb[2]})`;
const plannerColour = (name) => PLANNER_COLOURS[name] || "#000";
const plannerDash = (name) => PLANNER_DASHES[name] || null;

// An SINR tile's pixel is a step of the server's viridis table over serverRange(): the page reads each
// pixel's value back (to 1/255 of that range) and paints it over the range it shows.
function nearestViridis(r, g, b) {
  let best = 0, bd = Infinity;
  VIRIDIS.forEach((c, i) => { const d = (c[0] - r) ** 2 + (c[1] - g) ** 2 + (c[2] - b) ** 2; if (d < bd) { bd = d; best = i; } });
  return best;
}

function decodeSinr(data) {
  const n = data.length >> 2, idx = new Int16Array(n);
  for (let i = 0, o = 0; i < n; i++, o += 4) {
    if (data[o + 3] === 0) { idx[i] = -1; continue; }
    const v = VIRIDIS_INDEX.get((data[o] << 16) | (data[o + 1] << 8) | data[o + 2]);
    idx[i] = v === undefined ? nearestViridis(data[o], data[o + 1], data[o + 2]) : v;
  }
  return idx;
}

// server step -> the step of the page's range
function remapTable() {
  const [flo, fhi] = serverRange(), [lo, hi] = sinrRange(), t = new Uint8Array(256);
  for (let i = 0; i < 256; i++) t[i] = Math.round(clamp01((flo + i / 255 * (fhi - flo) - lo) / (hi - lo)) * 255);
  return t;
}

function paintSinr(canvas, remap) {
  const idx = canvas.sinrSteps;
  if (!idx) return;
  const g = canvas.getContext("2d"), img = g.createImageData(canvas.width, canvas.height), d = img.data;
  for (let i = 0, o = 0; i < idx.length; i++, o += 4) {
    const v = idx[i];
    if (v < 0) continue;
    const c = VIRIDIS[remap[v]];
    d[o] = c[0]; d[o + 1] = c[1]; d[o + 2] = c[2]; d[o + 3] = 255;
  }
  g.putImageData(img, 0, 0);
}

// The spread range: the SINR_QUANTILES of the values of the loaded tiles, whole dB, at least MIN_SPREAD_DB
// wide, within what the tiles carry (serverRange: the server clips there).
function fitRange() {
  const counts = new Float64Array(256);
  let total = 0;
  if (!leaf.data) return null;
  for (const t of Object.values(leaf.data._tiles)) {
    const idx = t.current && t.el.sinrSteps;
    if (!idx) continue;
    for (let i = 0; i < idx.length; i++) if (idx[i] >= 0) { counts[idx[i]]++; total++; }
  }
  if (!total) return null;
  const at = (q) => { let c = 0; for (let i = 0; i < 256; i++) { c += counts[i]; if (c >= q * total) return i; } return 255; };
  const [flo, fhi] = serverRange(), db = (i) => flo + i / 255 * (fhi - flo);
  let lo = Math.floor(db(at(SPREAD_QUANTILES[0]))), hi = Math.ceil(db(at(SPREAD_QUANTILES[1])));
  if (hi - lo < MIN_SPREAD_DB) { lo = Math.floor((lo + hi) / 2 - MIN_SPREAD_DB / 2); hi = lo + MIN_SPREAD_DB; }
  if (lo < flo) { hi = Math.min(fhi, hi + flo - lo); lo = flo; }
  if (hi > fhi) { lo = Math.max(flo, lo - (hi - fhi)); hi = fhi; }
  return [lo, hi];
}

const layerKey = (l) => l && `${state.map.map_id}|${l.band}|${l.agl}`;

// spread the colours over the SINR values now in view (the spread mode, on the SINR layer)
function applyFit() {
  if (!leaf.data || !state.layer || state.layer.layer !== "sinr" || state.colour.mode !== "spread") return;
  const r = fitRange();
  if (r) state.colour = { mode: "spread", range: r, key: layerKey(state.layer) };
  leaf.data.repaint();
  leaf.data.setOpacity(Number($("opacity").value) / 100);
  leaf.data.waiting = false;
  drawLegend();
  redrawProfile();
}

function setColourMode(mode) {
  state.colour = { mode, range: null, key: null };
  if (mode === "spread") applyFit();
  else if (leaf.data) { leaf.data.repaint(); drawLegend(); redrawProfile(); }
  $("refit").disabled = mode !== "spread";
}

// -- the Leaflet map ------------------------------------------------------------------------------------------
function initMap() {
  leaf.map = L.map("map", { zoomSnap: 1, maxZoom: 22 }); // whole zooms: unscaled tiles, no seams
  leaf.map.attributionControl.setPrefix("Leaflet");
  L.control.scale({ imperial: false, maxWidth: 140, position: "bottomleft" }).addTo(leaf.map);
  leaf.area = L.layerGroup().addTo(leaf.map);
  leaf.sites = L.layerGroup().addTo(leaf.map);
  leaf.paths = L.layerGroup().addTo(leaf.map);
  leaf.marks = L.layerGroup().addTo(leaf.map);
  leaf.zones = L.layerGroup().addTo(leaf.map);
  leaf.check = L.layerGroup().addTo(leaf.map);
  leaf.fleet = L.layerGroup().addTo(leaf.map);
  leaf.fleetNow = L.layerGroup().addTo(leaf.map);
  leaf.map.setView([0, 0], 2);
  leaf.map.on("click", onMapClick);
  let timer = 0;
  leaf.map.on("mousemove", (e) => {
    $("cursor").textContent = `lon ${e.latlng.lng.toFixed(6)}, lat ${e.latlng.lat.toFixed(6)}`;
    clearTimeout(timer);
    timer = setTimeout(() => showReadout(e.latlng), READOUT_PAUSE_MS);
  });
  leaf.map.on("mouseout", () => clearTimeout(timer));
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

// The data layer's tiles, fetched with the key too, drawn on canvases: SINR tiles keep the value step of
// each pixel so that the page can paint them over another range (the spread scale) without asking again.
const DataTiles = L.GridLayer.extend({
  initialize(url, layer, options) {
    L.GridLayer.prototype.initialize.call(this, options);
    this.url = url;
    this.layer = layer;
  },
  createTile(coords, done) {
    const tile = document.createElement("canvas");
    tile.width = tile.height = 256;
    api(L.Util.template(this.url, coords)).then((r) => r.blob()).then((b) => createImageBitmap(b)).then((bmp) => {
      const g = tile.getContext("2d", { willReadFrequently: true });
      g.drawImage(bmp, 0, 0);
      if (bmp.close) bmp.close();
      if (this.layer === "sinr") {
        tile.sinrSteps = decodeSinr(g.getImageData(0, 0, tile.width, tile.height).data);
        if (state.colour.range) paintSinr(tile, remapTable());
      }
      state.tilesLoaded++;
      done(null, tile);
    }).catch((e) => done(e, tile));
    return tile;
  },
  repaint() {
    if (this.layer !== "sinr") return;
    const remap = remapTable();
    for (const t of Object.values(this._tiles)) paintSinr(t.el, remap);
  },
});

function bboxLatLng() {
  const [w, s, e, n] = state.map.bounds.bbox_lonlat;
  return L.latLngBounds([s, w], [n, e]);
}

function inArea(latlng) {
  const b = state.map && state.map.bounds.bbox_lonlat;
  return !!b && latlng.lng >= b[0] && latlng.lng <= b[2] && latlng.lat >= b[1] && latlng.lat <= b[3];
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
  if (!state.map || !state.tiles) { drawLegend(); return; }
  const t = state.tiles, layer = $("layer-select").value;
  state.layer = { layer, band: state.band, agl: Number($("agl").value) };
  // a new SINR layer in the spread mode stays hidden until its tiles are in and the range is fitted
  const waiting = layer === "sinr" && state.colour.mode === "spread" && state.colour.key !== layerKey(state.layer);
  leaf.data = new DataTiles(tileUrl(layer), layer, { maxZoom: 22, maxNativeZoom: t.maxzoom, minNativeZoom: t.minzoom,
    minZoom: Math.max(0, t.minzoom - 2), bounds: bboxLatLng(), opacity: waiting ? 0 : Number($("opacity").value) / 100,
    attribution: `covpath ${state.band}` });
  leaf.data.waiting = waiting;
  leaf.data.on("load", () => { if (leaf.data && leaf.data.waiting) applyFit(); });
  leaf.data.addTo(leaf.map);
  leaf.data.setZIndex(2);
  $("refit").disabled = layer !== "sinr" || state.colour.mode !== "spread";
  $("scale-select").disabled = layer !== "sinr";
  drawLegend();
}

function meanAt(band, agl) {
  const rows = state.map && state.map.height_summary && state.map.height_summary[band];
  if (!rows || !rows.length) return null;
  return rows.reduce((b, r) => (Math.abs(r.agl - agl) < Math.abs(b.agl - agl) ? r : b)).mean_sinr_db;
}

// the SINR colour bar of the shown range, its ends marked as clipped (values beyond get the end colours)
function sinrBar(box) {
  const [lo, hi] = sinrRange();
  const stops = [...Array(11).keys()].map((k) => css(viridis(k / 10))).join(",");
  box.append(el("span", { textContent: `SINR ≤ ${lo} dB` }),
    el("span", { className: "bar", style: `background: linear-gradient(to right, ${stops})` }),
    el("span", { textContent: `≥ ${hi} dB` }));
}

function drawLegend() {
  const box = $("legend"), layer = $("layer-select").value, agl = $("agl").value;
  box.innerHTML = "";
  box.dataset.layer = layer;
  const label = (text, cls) => box.appendChild(el("span", { textContent: text, className: cls || "" }));
  if (!state.map) return;
  if (layer === "sinr") {
    sinrBar(box);
    const [flo, fhi] = serverRange(), mean = meanAt(state.band, Number(agl));
    label(`at ${agl} m AGL`);
    if (state.colour.range) {
      label(`spread over ${100 * SPREAD_QUANTILES[0]}–${100 * SPREAD_QUANTILES[1]} % of the values in view; ` +
        `the tiles carry ${flo} to ${fhi} dB`, "note");
    } else label(`fixed scale of the server's tiles (${flo} to ${fhi} dB, clipped)`, "note");
    if (mean !== null) label(`map mean at this height ${fmt(mean, 1)} dB`, "note");
    label("clear: inside buildings", "note");
  } else if (layer === "outage") {
    box.append(el("span", { className: "swatch", style: `background: ${css(OUTAGE_RGB)}` }));
    label(`outage (SINR <= ${OUTAGE_DB} dB) at ${agl} m AGL`);
  } else {
    const cells = state.map.cells || [];
    label(`serving cell at ${agl} m AGL:`);
    const list = box.appendChild(el("span", { className: "cells" }));
    cells.slice(0, 40).forEach((c, i) => {
      list.append(el("span", { className: "cell" }, el("span", { className: "swatch", style: `background: ${TAB20[i % TAB20.length]}` }), c));
    });
    if (cells.length > 40) label(`and ${cells.length - 40} more`);
    if (cells.length > TAB20.length) label(`colours repeat every ${TAB20.length} cells: point at the map for the cell's name`, "note");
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
  const labelled = state.sites.length <= SITE_LABELS_MAX;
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
      .bindTooltip(labelled ? s.id : `${s.id}: ${s.height_agl} m above ground`,
        { permanent: labelled, direction: "right", offset: [6, 0], className: "site-label" })
      .addTo(leaf.sites);
  }
}

function drawArea() {
  leaf.area.clearLayers();
  if (!state.map || !state.map.bounds.bbox_lonlat) return;
  L.rectangle(bboxLatLng(), { color: "#2463d1", weight: 1.5, dashArray: "6 5", fill: false, interactive: false })
    .addTo(leaf.area);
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

// Paths in planner colours and dashes, the first drawn widest so that overlapping ones stay visible (the
// white halos all below the lines: one path's halo must not cover the path under it); legs whose both
// nodes are in outage drawn over them in red. A hovered path (or table row) is picked out.
function drawPaths() {
  leaf.paths.clearLayers();
  leaf.lines = {};
  state.drawn = {};
  state.highlight = null;
  const n = state.paths.length, weightOf = (k) => 3 + 2 * (n - k);
  const latlngs = state.paths.map((p) => p.feature.geometry.coordinates.map(([lon, lat]) => [lat, lon]));
  const halos = latlngs.map((ll, k) => L.polyline(ll, { color: "#fff", weight: weightOf(k) + 3, opacity: 0.7,
    interactive: false }).addTo(leaf.paths));
  state.paths.forEach((p, k) => {
    const sinr = p.feature.properties.sinr_db, ll = latlngs[k], halo = halos[k];
    const weight = weightOf(k), dash = plannerDash(p.planner);
    const line = L.polyline(ll, { color: plannerColour(p.planner), weight, dashArray: dash, lineCap: dash ? "butt" : "round" })
      .bindTooltip(p.planner, { sticky: true }).addTo(leaf.paths);
    line.on("mouseover", () => highlight(p.planner));
    line.on("mouseout", () => highlight(null));
    const legs = [];
    for (let i = 1; i < ll.length; i++) if (sinr[i - 1] <= OUTAGE_DB && sinr[i] <= OUTAGE_DB) legs.push([ll[i - 1], ll[i]]);
    const outage = legs.length
      ? L.polyline(legs, { color: css(OUTAGE_RGB), weight: 3, dashArray: "4 4", interactive: false }) : null;
    leaf.lines[p.planner] = { halo, line, outage, weight, order: k };
    state.drawn[p.planner] = ll.length;
  });
  for (const l of Object.values(leaf.lines)) if (l.outage) l.outage.addTo(leaf.paths); // on top of every path
}

// Pick one planner's path out (map, table row, profile), or none.
function highlight(planner) {
  if (state.highlight === planner) return;
  state.highlight = planner;
  const all = Object.entries(leaf.lines).sort((a, b) => a[1].order - b[1].order);
  for (const [name, l] of all) {
    const on = planner === null || name === planner;
    l.line.setStyle({ opacity: on ? 1 : 0.25, weight: name === planner ? l.weight + 3 : l.weight });
    l.halo.setStyle({ opacity: on ? 0.7 : 0.15 });
    if (l.outage) l.outage.setStyle({ opacity: on ? 1 : 0.25 });
  }
  if (planner && leaf.lines[planner]) {
    const l = leaf.lines[planner];
    l.halo.bringToFront(); l.line.bringToFront(); if (l.outage) l.outage.bringToFront();
  } else { // the drawing order back: halos, lines, outage legs
    for (const [, l] of all) l.halo.bringToFront();
    for (const [, l] of all) l.line.bringToFront();
    for (const [, l] of all) if (l.outage) l.outage.bringToFront();
  }
  document.querySelectorAll("#metrics tbody tr").forEach((tr) => tr.classList.toggle("hl", tr.dataset.planner === planner));
  redrawProfile();
}

// -- what is under the pointer: GET /v1/maps/{id}/point, when it rests or on a click/tap ----------------------
const pointCache = new Map();
let readoutSeq = 0;

function queryPoint(lat, lon) {
  const agl = $("agl").value, key = [state.map.map_id, state.band, agl, lon.toFixed(7), lat.toFixed(7)].join("|");
  if (!pointCache.has(key)) {
    const q = new URLSearchParams({ band: state.band, lon: lon.toFixed(7), lat: lat.toFixed(7), agl });
    const pr = apiJson(`/v1/maps/${state.map.map_id}/point?${q}`);
    pr.catch((e) => { if (!(e instanceof ApiError) || e.status !== 422) pointCache.delete(key); });
    pointCache.set(key, pr);
    if (pointCache.size > 400) pointCache.delete(pointCache.keys().next().value);
  }
  return pointCache.get(key);
}

// Ask for the point at `latlng` and show its SINR and serving cell; resolves to {outside: bool}.
async function showReadout(latlng) {
  if (!state.map || !state.map.bounds.bbox_lonlat || !state.band) return { outside: false };
  const seq = ++readoutSeq, agl = $("agl").value, box = $("readout");
  const pos = { lon: Number(latlng.lng.toFixed(7)), lat: Number(latlng.lat.toFixed(7)), agl: Number(agl) };
  if (!inArea(latlng)) {
    box.textContent = "outside the map's area";
    state.readout = { ...pos, outside: true };
    return { outside: true };
  }
  box.classList.add("pending");
  try {
    const doc = await queryPoint(latlng.lat, latlng.lng);
    if (seq !== readoutSeq) return { outside: false };
    box.innerHTML = "";
    if (doc.inside_obstacle) {
      box.append(`inside a building at ${agl} m AGL (roof ${fmt(doc.surface - doc.ground, 1)} m above ground)`);
    } else {
      const k = state.map.cells.indexOf(doc.serving_cell);
      box.append(el("span", { className: "swatch", style: `background: ${css(sinrRgb(doc.sinr_db))}` }),
        el("b", { textContent: `SINR ${fmt(doc.sinr_db, 1)} dB` }), doc.outage ? " (outage)" : "", ", serving ",
        el("span", { className: "swatch", style: `background: ${k >= 0 ? TAB20[k % TAB20.length] : "#fff"}` }),
        el("b", { textContent: doc.serving_cell || "none" }), ` at ${agl} m AGL`, doc.feasible ? "" : ", not flyable here");
    }
    state.readout = { ...pos, sinr_db: doc.sinr_db, serving_cell: doc.serving_cell, inside: doc.inside_obstacle,
      outage: doc.outage, outside: false };
    return { outside: false };
  } catch (e) {
    if (seq !== readoutSeq) return { outside: false };
    const outside = e instanceof ApiError && e.problem && e.problem.code === "outside-area";
    box.textContent = outside ? "outside the map's area" : `no reading here: ${describe(e).title}`;
    state.readout = { ...pos, outside, error: describe(e).title };
    return { outside };
  } finally {
    if (seq === readoutSeq) box.classList.remove("pending");
  }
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
  }, $("map-controls"));
}

async function selectMap(mapId) {
  await guarded("Loading the map", async () => {
    const info = await apiJson(`/v1/maps/${mapId}`);
    state.map = info;
    state.tiles = info.tiles || null;
    state.start = state.goal = null;
    state.clickNext = "start";
    state.colour = { mode: $("scale-select").value, range: null, key: null };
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
      setBaseLayer(); setDataLayer(); leaf.sites.clearLayers(); drawArea(); drawMarks();
      return;
    }
    $("map-status").textContent += `; its area (dashed): ${bboxText()}`;
    leaf.map.fitBounds(bboxLatLng(), { animate: false });
    setBaseLayer();
    setDataLayer();
    drawArea();
    drawSites();
    drawMarks();
  }, $("map-controls"));
}

function setPosition(which, lat, lon) {
  $(`${which}-lon`).value = r6(lon); $(`${which}-lat`).value = r6(lat);
  state[which] = { lon: r6(lon), lat: r6(lat) };
  markInvalid([`${which}-lon`, `${which}-lat`], false);
}

// A click outside the map's area is refused at once, with a message where it happened.
function refuseClick(latlng) {
  const msg = `Outside the map's area (${bboxText()}): click inside the dashed outline.`;
  state.refused = { lon: latlng.lng, lat: latlng.lat, message: msg, at: Date.now() };
  L.popup({ className: "refused", maxWidth: 240, autoPanPadding: [12, 12] }).setLatLng(latlng)
    .setContent(el("span", { textContent: msg })).openOn(leaf.map);
  const hint = $("click-hint");
  hint.textContent = msg;
  hint.classList.add("warn");
}

function onMapClick(ev) {
  if (!state.map || !state.map.bounds.bbox_lonlat) return;
  if (!inArea(ev.latlng)) { refuseClick(ev.latlng); showReadout(ev.latlng); return; }
  const which = state.clickNext;
  const before = { pos: state[which], lon: $(`${which}-lon`).value, lat: $(`${which}-lat`).value };
  setPosition(which, ev.latlng.lat, ev.latlng.lng);
  state.clickNext = which === "start" ? "goal" : "start";
  const hint = $("click-hint");
  hint.classList.remove("warn");
  hint.textContent = which === "start" ? "Now click the goal." : "Click Plan (or click again for a new start).";
  leaf.map.closePopup();
  drawMarks();
  // the lon/lat box is a little larger than the area (a rectangle of the map's CRS): the point query knows
  showReadout(ev.latlng).then((r) => {
    if (!r.outside || !state[which] || state[which].lon !== r6(ev.latlng.lng) || state[which].lat !== r6(ev.latlng.lat)) return;
    state[which] = before.pos;
    $(`${which}-lon`).value = before.lon; $(`${which}-lat`).value = before.lat;
    state.clickNext = which;
    drawMarks();
    refuseClick(ev.latlng);
  });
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
function pathRequest(planner, start, goal) {
  const body = { map: state.map.map_id, band: state.band, planner, start, goal };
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
  const here = $("plan-actions");
  if (!state.map) { showError(new Error("select or build a map first"), "Planning", here); return; }
  const planners = [...document.querySelectorAll("input[name=planner]:checked")].map((e) => e.value);
  if (!planners.length) { showError(new PageError("pick at least one planner", ["planner"]), "Planning", here); return; }
  clearError();
  const s = readPoint("start"), g = readPoint("goal");
  if (s.errors.length || g.errors.length) {
    $("plan-status").textContent = "";
    showError(pointError([...s.errors, ...g.errors]), "Planning", here);
    return;
  }
  $("plan").disabled = true;
  $("plan-status").textContent = "planning...";
  state.planning = true;
  state.start = s.point; state.goal = g.point;
  drawMarks();
  state.lastRequest = pathRequest(planners[0], s.point, g.point);
  const band = state.band;
  try {
    const results = await Promise.allSettled(planners.map(async (planner) => {
      const body = pathRequest(planner, s.point, g.point);
      const feature = await (await planOne(body)).json();
      return { planner, body, feature, metrics: feature.properties.metrics };
    }));
    if (band !== state.band) return; // the band changed while planning: these results are stale
    state.paths = results.filter((x) => x.status === "fulfilled").map((x) => x.value);
    state.results = { band, agl: s.point.agl };
    const failed = results.filter((x) => x.status === "rejected");
    $("plan-status").textContent = `${state.paths.length} of ${planners.length} planned (${band})`;
    if (failed.length) showError(failed[0].reason, "Planning", here);
    renderTable();
    drawPaths();
    if (state.paths.length) {
      await guarded("The profile", async () => drawProfile(await loadSection(state.paths[0].body)), $("profile-wrap"));
    } else drawProfile(null);
  } finally {
    $("plan").disabled = false;
    state.planning = false;
    revealError();
  }
}

const fmt = (v, d) => (v === null || v === undefined || Number.isNaN(v) ? "-" : Number(v).toFixed(d));

// a short line in the planner's colour and dash (legends, table rows)
function lineSwatch(planner) {
  const ns = "http://www.w3.org/2000/svg", svg = document.createElementNS(ns, "svg"), line = document.createElementNS(ns, "line");
  svg.setAttribute("width", "28"); svg.setAttribute("height", "10"); svg.setAttribute("class", "line-swatch");
  svg.setAttribute("aria-hidden", "true");
  for (const [k, v] of Object.entries({ x1: 1, y1: 5, x2: 27, y2: 5, stroke: plannerColour(planner), "stroke-width": 4 })) line.setAttribute(k, v);
  const dash = plannerDash(planner);
  if (dash) line.setAttribute("stroke-dasharray", dash.split(" ").map((x) => Number(x) / 2).join(" "));
  svg.appendChild(line);
  return svg;
}

const METRICS = [["mean_sinr_db", "mean SINR (dB)"], ["outage_percent", "outage (%)"], ["outages", "outages (m)"],
  ["length_m", "length (m)"], ["handovers", "handovers"]];

function renderTable() {
  const tb = document.querySelector("#metrics tbody");
  tb.innerHTML = "";
  $("metrics-caption").textContent = state.paths.length
    ? `Band ${state.results.band}: outage (%) is the share of the path nodes (about one per metre) with SINR <= ${OUTAGE_DB} dB`
    : "No paths yet.";
  $("metrics-hint").hidden = state.paths.length < 2;
  for (const p of state.paths) {
    const m = p.metrics, tr = document.createElement("tr");
    tr.dataset.planner = p.planner;
    const outages = m.outage_lengths_m.length ? m.outage_lengths_m.map((v) => fmt(v, 1)).join(", ") : "none";
    const cells = [fmt(m.mean_sinr_db, 2), fmt(100 * m.outage_probability, 1), outages, fmt(m.length_m, 1),
      String(m.handovers)];
    const name = el("th", { scope: "row", className: "planner" }, lineSwatch(p.planner), p.planner);
    tr.appendChild(name);
    cells.forEach((c, i) => {
      const td = el("td", { textContent: c });
      td.dataset.metric = ["mean_sinr_db", "outage_percent", "outage_lengths_m", "length_m", "handovers"][i];
      td.dataset.label = METRICS[i][1];
      tr.appendChild(td);
    });
    tr.appendChild(el("td", { className: "dl" }, downloadMenu(p)));
    tr.addEventListener("mouseenter", () => highlight(p.planner));
    tr.addEventListener("mouseleave", () => highlight(null));
    tr.addEventListener("focusin", () => highlight(p.planner));
    tb.appendChild(tr);
  }
  fitTable();
}

// The metrics are a table when it fits its box, one card per path when it would not (a phone).
function fitTable() {
  const wrap = $("metrics-wrap"), table = $("metrics");
  wrap.classList.remove("cards");
  if (table.scrollWidth > wrap.clientWidth + 0.5) wrap.classList.add("cards");
  state.tableLayout = wrap.classList.contains("cards") ? "cards" : "table";
}

// One control per row: a menu of the formats of GET /v1/formats.
function downloadMenu(p) {
  const menu = el("details", { className: "dl-menu" });
  const summary = el("summary", { title: `download the ${p.planner} path` },
    el("span", { textContent: "Download", className: "dl-word" }));
  summary.setAttribute("aria-label", `download the ${p.planner} path`);
  const list = el("div", { className: "dl-list" });
  list.setAttribute("role", "menu");
  for (const f of state.formats) {
    const b = el("button", { type: "button", className: `download-${f.name}`, title: f.label },
      el("span", { className: "dl-name", textContent: SHORT_FORMAT[f.name] || f.name }),
      el("span", { className: "dl-ext", textContent: f.extension }));
    b.dataset.format = f.name;
    b.setAttribute("role", "menuitem");
    b.addEventListener("click", () => { menu.open = false; download(p, f.name); });
    list.appendChild(b);
  }
  menu.append(summary, list);
  menu.addEventListener("toggle", () => {
    if (!menu.open) return;
    document.querySelectorAll("details.dl-menu[open]").forEach((d) => { if (d !== menu) d.open = false; });
    const intent = list.querySelector(".download-intent");
    if (intent) { // an operational intent needs the take-off time
      const ok = !!(departure() || (p.body.mission && p.body.mission.departure));
      intent.setAttribute("aria-disabled", String(!ok));
      intent.title = ok ? intent.title.replace(/ \(needs.*$/, "") : `${(intent.title || "").replace(/ \(needs.*$/, "")} ` +
        "(needs a Departure (UTC): set it in the Airspace panel)";
    }
    // open upwards when there is no room below
    list.classList.remove("up");
    const r = list.getBoundingClientRect();
    if (r.bottom > window.innerHeight && r.height < menu.getBoundingClientRect().top) list.classList.add("up");
  });
  return menu;
}

// Downloads are named after the planner and the band (caastar-lte1800.plan), whatever the server calls them.
function saveBlob(blob, name) {
  const a = document.createElement("a"), url = URL.createObjectURL(blob);
  a.href = url; a.download = name;
  document.body.appendChild(a); a.click(); a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 60000);
  state.lastDownload = name;
}

async function download(p, format) {
  await guarded("Download", async () => {
    const f = state.formats.find((x) => x.name === format) || { extension: `.${format}` };
    const name = `${p.planner}-${p.body.band}${f.extension}`;
    let blob;
    if (format === "geojson") {
      blob = new Blob([JSON.stringify(p.feature, null, 1)], { type: "application/geo+json" });
    } else {
      let body = p.body;
      if (format === "intent" && !(body.mission && body.mission.departure)) {
        const dep = departure();
        if (!dep) {
          throw new PageError("an operational intent needs the take-off time: set Departure (UTC) in the Airspace " +
            "panel, then download it again", ["mission.departure"], "Missing departure");
        }
        body = { ...body, mission: { ...(body.mission || {}), departure: dep } };
      }
      blob = await (await planOne(body, format)).blob();
    }
    saveBlob(blob, name);
  }, $("metrics-wrap"));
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

// round values (1, 2 or 5 times a power of ten apart) between lo and hi, about n of them
function niceTicks(lo, hi, n) {
  const raw = (hi - lo) / Math.max(n, 1), p = 10 ** Math.floor(Math.log10(raw || 1));
  const step = [1, 2, 5, 10].map((m) => m * p).find((v) => v >= raw) || 10 * p;
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-9; v += step) out.push(Math.round(v * 1e6) / 1e6);
  return out;
}

const redrawProfile = () => drawProfile(state.section, true);

function drawProfileLegend(lines) {
  const box = $("profile-legend");
  box.innerHTML = "";
  if (!lines.length) return;
  for (const l of lines) {
    const item = el("span", { className: "item" + (state.highlight === l.planner ? " hl" : "") }, lineSwatch(l.planner), l.planner);
    item.dataset.planner = l.planner;
    box.appendChild(item);
  }
  const bar = el("span", { className: "item" });
  sinrBar(bar);
  box.append(bar, el("span", { className: "note", textContent: "dark: buildings, brown: ground, dashed: floor and " +
    "ceiling, red rings: outage" }));
}

// The canvas is as wide as its box (never under PROFILE_MIN_W CSS px: it scrolls sideways inside the box
// on a phone), drawn at the screen's pixel density with 12 px text.
function drawProfile(sec, keep) {
  state.section = sec || null;
  const cv = $("profile-canvas"), wrap = $("profile-wrap"), dpr = window.devicePixelRatio || 1;
  const W = Math.max(PROFILE_MIN_W, Math.floor(wrap.clientWidth) - 2), H = W < 800 ? 300 : 340;
  cv.style.width = `${W}px`; cv.style.height = `${H}px`;
  cv.width = Math.round(W * dpr); cv.height = Math.round(H * dpr);
  const g = cv.getContext("2d");
  g.setTransform(1, 0, 0, 1, 0, 0);
  g.clearRect(0, 0, cv.width, cv.height);
  if (!keep) state.highlight = state.highlight && state.paths.some((p) => p.planner === state.highlight) ? state.highlight : null;
  state.profile = { drawn: {}, samples: 0 };
  $("profile-caption").textContent = "";
  if (!sec || !state.paths.length) {
    drawProfileLegend([]);
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.fillStyle = "#5b6578"; g.font = "13px system-ui, sans-serif";
    g.fillText("Plan a path to see the section along start → goal.", 16, 28);
    return;
  }
  const L0 = 58, R = 16, T = 12, B = 44;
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
  // every device pixel of the plot: the sample under it, then ground (brown), surface (dark) or SINR
  const px = Math.round(pw * dpr), py = Math.round(ph * dpr), img = g.createImageData(px, py);
  for (let i = 0; i < px; i++) {
    const k = Math.min(n - 1, Math.max(0, Math.round((i + 0.5) / px * (n - 1))));
    const col = sec.sinr_db[k], ground = sec.ground[k], surface = sec.surface[k];
    for (let j = 0; j < py; j++) {
      const z = zhi - (j + 0.5) / py * (zhi - zlo), o = 4 * (j * px + i);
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
  g.putImageData(img, Math.round(L0 * dpr), Math.round(T * dpr));
  g.setTransform(dpr, 0, 0, dpr, 0, 0); // the rest in CSS px
  // the guard floor and the ceiling, dashed
  const trace = (d, z) => { g.beginPath(); d.forEach((dd, i) => (i ? g.lineTo(X(dd), Y(z[i])) : g.moveTo(X(dd), Y(z[i])))); g.stroke(); };
  const sd = sec.ground.map((_, k) => k * sec.step_m);
  g.setLineDash([5, 4]); g.strokeStyle = "rgba(255,255,255,0.8)"; g.lineWidth = 1;
  trace(sd, sec.floor); trace(sd, sec.ceiling.map((z) => Math.min(z, zhi)));
  // paths: planner colour and dash on a white halo, nodes in outage ringed red; the picked-out one last
  const order = [...lines].sort((a, b) => (a.planner === state.highlight) - (b.planner === state.highlight));
  for (const l of order) {
    const dim = state.highlight && l.planner !== state.highlight, wide = l.planner === state.highlight ? 2 : 0;
    g.globalAlpha = dim ? 0.3 : 1;
    g.setLineDash([]);
    g.strokeStyle = "rgba(255,255,255,0.9)"; g.lineWidth = 5 + wide; trace(l.dist, l.amsl);
    const dash = plannerDash(l.planner);
    g.setLineDash(dash ? dash.split(" ").map(Number) : []);
    g.strokeStyle = plannerColour(l.planner); g.lineWidth = 2.5 + wide; trace(l.dist, l.amsl);
    g.setLineDash([]);
    g.strokeStyle = css(OUTAGE_RGB); g.lineWidth = 1;
    l.dist.forEach((dd, i) => {
      if (l.sinr[i] <= OUTAGE_DB) { g.beginPath(); g.arc(X(dd), Y(l.amsl[i]), 3, 0, 2 * Math.PI); g.stroke(); }
    });
    state.profile.drawn[l.planner] = l.dist.length;
  }
  g.globalAlpha = 1;
  // axes
  g.strokeStyle = "#333"; g.lineWidth = 1; g.strokeRect(L0, T, pw, ph);
  g.fillStyle = "#333"; g.font = "12px system-ui, sans-serif";
  g.textAlign = "right";
  for (const z of niceTicks(zlo, zhi, Math.max(3, Math.floor(ph / 50)))) {
    g.fillText(String(z), L0 - 6, Y(z) + 4);
    g.beginPath(); g.moveTo(L0 - 3, Y(z)); g.lineTo(L0, Y(z)); g.stroke();
  }
  g.textAlign = "center";
  for (const dd of niceTicks(0, len, Math.max(2, Math.floor(pw / 90)))) {
    g.fillText(String(dd), X(dd), H - B + 16);
    g.beginPath(); g.moveTo(X(dd), T + ph); g.lineTo(X(dd), T + ph + 3); g.stroke();
  }
  g.fillText("distance along start → goal (m)", L0 + pw / 2, H - 8);
  g.save(); g.translate(14, T + ph / 2); g.rotate(-Math.PI / 2);
  g.fillText("altitude AMSL (m)", 0, 0); g.restore();
  g.textAlign = "start";
  drawProfileLegend(lines);
  const top = sec.surface.reduce((b, v, k) => (v > sec.surface[b] ? k : b), 0);
  state.profile = Object.assign(state.profile, { samples: n, band: sec.band, surfaceMax: sec.surface[top],
    surfaceMaxAt: top * sec.step_m, cssWidth: W, fontPx: 12,
    frame: { left: Math.round(L0 * dpr), top: Math.round(T * dpr), width: px, height: py, length: len, zlo, zhi } });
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
  }, $("build-row"));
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
  }, $("city-form"));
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
  }, $("build-status"));
}

// -- planners and formats: the core's registries (GET /v1/planners, /v1/formats) ---------------------------
async function loadCatalog() {
  await guarded("Listing planners", async () => {
    const [pl, fm] = await Promise.all([apiJson("/v1/planners"), apiJson("/v1/formats")]);
    state.formats = fm.formats; // the intent needs a departure time: its menu item says so (downloadMenu)
    const box = $("planners");
    box.querySelectorAll("label").forEach((l) => l.remove());
    pl.planners.forEach((p, i) => {
      if (!PLANNER_COLOURS[p.name]) {
        PLANNER_COLOURS[p.name] = SPARE_COLOURS[i % SPARE_COLOURS.length];
        PLANNER_DASHES[p.name] = SPARE_DASHES[i % SPARE_DASHES.length];
      }
      const label = document.createElement("label");
      label.title = `${p.label}: ${p.summary}`;
      const input = document.createElement("input");
      input.type = "checkbox"; input.name = "planner"; input.value = p.name;
      input.checked = DEFAULT_TICKED.includes(p.name);
      label.appendChild(input);
      label.appendChild(document.createTextNode(` ${p.name}`));
      box.appendChild(label);
    });
  }, $("planners"));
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
  }, $("zones-form"));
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
  if (!f) { showError(new PageError("choose a zone file first", ["zones-file"]), "Uploading zones", $("zones-form")); return; }
  await guarded("Uploading zones", async () => {
    const doc = await apiJson(`/v1/zones?name=${encodeURIComponent(f.name)}`, { method: "POST", body: await f.text(),
      headers: { "Content-Type": "application/json" } });
    $("check-status").textContent = `zone set ${doc.id}: ${doc.zones} zones (${doc.source})`;
    await loadZoneSets(doc.id);
  }, $("zones-form"), { fields: "file" });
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
  }, $("check-form"));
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
    saveBlob(new Blob([bytes], { type: doc.mission.media_type }), doc.mission.filename);
    $("check-status").textContent = `repaired (${fmt(100 * doc.changed_share, 1)} % of the track re-planned, ` +
      `${doc.mission.filename}): ${text}`;
  }, $("check-form"));
}

// -- fleets: POST /v1/fleets, then the paths with a time slider (who is where when) ---------------------------
async function planFleet(ev) {
  ev.preventDefault();
  clearError();
  const f = $("fleet-file").files[0];
  const here = $("fleet-form");
  if (!f) { showError(new PageError("choose a fleet file first (JSON: band, missions, ...)", ["fleet-file"]), "Planning the fleet", here); return; }
  if (!state.map) { showError(new Error("select or build a map first"), "Planning the fleet", here); return; }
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
  }, here, { fields: "file" });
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
// A typed lon, lat or AGL is read as people write it ("3,72", "51°04'N") and shown back as decimal
// degrees; one the page cannot read is named next to its box.
// (A box is read when it loses focus, often to a press on another control: the message, which moves what
// is below it, waits for the press to end so that the press is not lost.)
let pointerDown = false;
function afterPointer(fn) {
  if (!pointerDown) { fn(); return; }
  document.addEventListener("pointerup", () => setTimeout(fn, 0), { once: true, capture: true });
}

function onPointInput(which, k) {
  const box = $(`${which}-box`), input = $(`${which}-${k}`), field = `${which}.${k}`;
  const read = () => (k === "agl" ? parseHeight(input.value) : parseAngle(input.value, k));
  const r = read(), name = `${which === "start" ? "Start" : "Goal"} ${k === "agl" ? "AGL" : k}`;
  if (r.error) {
    markInvalid([input.id], true);
    afterPointer(() => {
      const now = read();
      if (!now.error || (!$("error").hidden && state.lastError && state.lastError.fields.includes(field))) return;
      showError(new PageError(`${name}: ${now.error}`, [field]), null, box);
    });
    return;
  }
  markInvalid([input.id], false);
  if (state.lastError && state.lastError.fields.length === 1 && state.lastError.fields[0] === field) clearError();
  if (r.value !== null && k !== "agl") input.value = r6(r.value);
  if (k === "agl") return;
  const p = readPoint(which);
  state[which] = p.point ? { lon: p.point.lon, lat: p.point.lat } : null;
  drawMarks();
}

function init() {
  initMap();
  $("api-key").value = apiKey();
  $("save-key").addEventListener("click", async () => {
    localStorage.setItem("covpath.apiKey", $("api-key").value.trim());
    clearError();
    await loadCatalog(); await loadCities(); await loadMaps(); await loadZoneSets();
  });
  $("error-close").addEventListener("click", clearError);
  document.addEventListener("pointerdown", () => { pointerDown = true; }, true);
  for (const ev of ["pointerup", "pointercancel"]) document.addEventListener(ev, () => { pointerDown = false; }, true);
  $("refresh-maps").addEventListener("click", () => loadMaps());
  $("map-select").addEventListener("change", (e) => selectMap(e.target.value));
  $("band-select").addEventListener("change", (e) => { state.band = e.target.value; clearResults(); setDataLayer(); });
  $("layer-select").addEventListener("change", setDataLayer);
  $("agl").addEventListener("input", () => { $("agl-value").textContent = $("agl").value; });
  $("agl").addEventListener("change", setDataLayer);
  $("opacity").addEventListener("input", () => {
    if (leaf.data && !leaf.data.waiting) leaf.data.setOpacity(Number($("opacity").value) / 100);
  });
  $("scale-select").addEventListener("change", (e) => setColourMode(e.target.value));
  $("refit").addEventListener("click", applyFit);
  for (const which of ["start", "goal"]) {
    for (const k of ["lon", "lat", "agl"]) {
      $(`${which}-${k}`).addEventListener("change", () => onPointInput(which, k));
    }
  }
  // download menus: one open at a time, closed by a click elsewhere or Escape
  document.addEventListener("click", (e) => {
    document.querySelectorAll("details.dl-menu[open]").forEach((d) => { if (!d.contains(e.target)) d.open = false; });
  });
  document.addEventListener("keydown", (e) => {
    if (e.key !== "Escape") return;
    document.querySelectorAll("details.dl-menu[open]").forEach((d) => { d.open = false; d.querySelector("summary").focus(); });
  });
  $("metrics").addEventListener("focusout", (e) => { if (!$("metrics").contains(e.relatedTarget)) highlight(null); });
  let resized = 0, tableWidth = 0;
  window.addEventListener("resize", () => { clearTimeout(resized); resized = setTimeout(redrawProfile, 150); });
  new ResizeObserver(([e]) => {
    if (Math.abs(e.contentRect.width - tableWidth) < 0.5) return;
    tableWidth = e.contentRect.width;
    fitTable();
  }).observe($("metrics-wrap"));
  drawProfile(null);
  $("plan").addEventListener("click", plan);
  $("city-form").addEventListener("submit", uploadCity);
  $("build").addEventListener("click", buildMap);
  $("zones-form").addEventListener("submit", uploadZones);
  $("zones-select").addEventListener("change", () => guarded("Drawing zones", drawZones, $("zones-form")));
  $("departure").addEventListener("change", () => guarded("Drawing zones", drawZones, $("zones-form")));
  $("check-form").addEventListener("submit", checkMission);
  $("repair-mission").addEventListener("click", repairMission);
  $("fleet-form").addEventListener("submit", planFleet);
  $("fleet-time").addEventListener("input", () => fleetAt(Number($("fleet-time").value)));
  Promise.all([loadCatalog(), loadCities(), loadMaps(), loadZoneSets()]).then(() => { state.ready = true; });
}

document.addEventListener("DOMContentLoaded", init);
